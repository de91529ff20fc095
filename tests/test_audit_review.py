"""The audit of a real trial reads at a glance: a summary first, key frames with the detections
drawn, plots over sim time with the events, long prompts collapsed, true event wall times."""

from __future__ import annotations

import base64
import io
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image
from trial_helpers import open_store

from sufia.records import Event, FrameRecord
from sufia.reports.audit import build_audit
from sufia.reports.audit_frames import BOX, CHOSEN, TOLERANCE, project
from sufia.runner import TrialSpec, run_trial

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def lifted(tmp_path_factory):
    root = tmp_path_factory.mktemp("audit_review")
    store = open_store(root)
    summary = run_trial(TrialSpec(task="needle_lift", seed=1), store)
    assert summary.success, summary.reason
    out = root / "audit.html"
    result = subprocess.run([sys.executable, "-m", "sufia.cli", "audit", summary.id, "--store", str(store.path),
                             "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    yield store, summary, out, root
    store.close()


def _image(uri: str) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))).convert("RGB")).astype(int)


def _near(pixels: np.ndarray, colour: tuple[int, int, int], tolerance: int = 40) -> np.ndarray:
    return np.all(np.abs(pixels - np.array(colour)) < tolerance, axis=-1)


def test_summary_comes_first_and_says_what_happened_and_why(lifted):
    _store, summary, out, _ = lifted
    html = out.read_text()
    assert html.index('id="summary"') < html.index('id="identity"') < html.index('id="timeline"')
    table = html[html.index('id="summary-table"'):html.index("</table>", html.index('id="summary-table"'))]
    assert "success" in table and "rule 1: succeeded" in table and "A trial that succeeded has no failure mode." in table
    assert "lowest point is at least 20 mm above" in table  # the criterion in force ...
    assert re.search(r"needle_lowest_point_m = 3\d\.\d mm", table)  # ... and the value measured against it
    for label in ("LLM turns", "Errors", "Replans", "Hand-backs"):
        assert f">{label}<" in table
    assert f">{summary.llm_calls} (0 without an answer)<" in table


def test_key_frames_show_the_detections_where_the_needle_is(lifted):
    store, summary, _out, _ = lifted
    doc = build_audit(store, summary.id)
    records = store.read_trial(summary.id).records
    frames = {r.meta.frame_index: r for r in records if isinstance(r, FrameRecord)}
    detect, *verifies = doc.key_frames
    assert detect.overlay.call == "detect_object"
    assert {"box", "circle", "grasp candidates", "chosen grasp"} <= set(detect.overlay.drawn)
    pixels = _image(detect.uri)
    scale = pixels.shape[0] / frames[detect.frame_index].frame.rgb.shape[0]
    (u, v), = project(frames[detect.frame_index].frame, np.array([detect.overlay.chosen_grasp])) * scale
    ring = _near(pixels, CHOSEN)
    assert ring.sum() > 30 and ring[int(v) - 12:int(v) + 13, int(u) - 12:int(u) + 13].sum() > 20  # at the chosen grasp
    assert _near(pixels, BOX).sum() > 100
    assert verifies and all(f.overlay.call == "verify_object" for f in verifies)
    assert [f.overlay.tolerance_m for f in verifies] == [0.008, 0.015]  # as the plan passed them
    assert _near(_image(verifies[0].uri), TOLERANCE).sum() > 50


def test_plots_collapsed_prompts_and_true_event_wall_times(lifted):
    store, summary, out, _ = lifted
    html = out.read_text()
    plots = html[html.index('id="trial-plots"'):]
    assert plots.count("<svg") >= 1 and "tool-tip height (mm)" in plots and "jaw opening (rad)" in plots
    assert "object height (mm)" in plots and "grasp" in plots
    system = html.index("LLM request #0")
    assert html.index('<details class="long">', system) < html.index("LLM response #0", system)  # the prompt is collapsed
    grasp = next(r for r in store.read_trial(summary.id).records if isinstance(r, Event) and r.event == "grasp")
    assert grasp.wall_time_s > 0.0
    row = html[html.rindex("<tr", 0, html.index("Event grasp")):html.index("Event grasp")]
    assert "0.000" not in row and f"{grasp.wall_time_s:.3f}" in row


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian package `chromium`)")
def test_audit_in_headless_chromium_shows_summary_plots_and_frames(lifted):
    _store, _summary, out, root = lifted
    profile = root / "chromium-profile"
    shot = root / "audit.png"
    subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                    f"--user-data-dir={profile}", "--hide-scrollbars", "--window-size=1280,1800",
                    f"--screenshot={shot}", out.as_uri()], capture_output=True, timeout=120, check=True)
    pixels = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    # the first screen holds the summary and the plots: the plot lines (matplotlib's C0 blue) are drawn
    plot_blue = np.all(np.abs(pixels - (0x1F, 0x77, 0xB4)) < 20, axis=-1)
    assert plot_blue[:1800].sum() > 300, "plots not visible on the first screen"
    print(f"screenshot: {shot}")
