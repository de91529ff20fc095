"""The html report and the html audit, opened in headless Chromium: tables, plots and images render."""

import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image
from report_trials import record_trial, run_cli, table1_specs

from sufia.store.store import Store

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian package `chromium`)")

# Appended to a copy of the page: records what the browser actually decoded and laid out.
PROBE = """<script>
window.addEventListener('load', () => {
  const imgs = [...document.images];
  document.body.dataset.imagesDecoded = imgs.filter(i => i.complete && i.naturalWidth > 0).length;
  document.body.dataset.imagesTotal = imgs.length;
  document.body.dataset.svgsDrawn = [...document.querySelectorAll('svg')].filter(s => s.getBoundingClientRect().width > 100).length;
  document.body.dataset.tableRows = document.querySelectorAll('table.report-table tbody tr').length;
  document.body.dataset.trialRows = document.querySelectorAll('table.trials-table tbody tr').length;
});
</script>"""


def chromium(tmp_path, *args):
    profile = tmp_path / "chromium-profile"
    profile.mkdir(exist_ok=True)
    command = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, check=True)


def probe(html_path, tmp_path):
    probed = tmp_path / f"probed-{html_path.name}"
    probed.write_text(html_path.read_text().replace("</body>", PROBE + "</body>"))
    dom = chromium(tmp_path, "--virtual-time-budget=5000", "--dump-dom", probed.as_uri()).stdout
    body = re.search(r"<body([^>]*)>", dom).group(1)
    return {k: int(v) for k, v in re.findall(r'data-([a-z-]+)="(\d+)"', body)}, dom


def screenshot(html_path, tmp_path, name):
    png = tmp_path / name
    chromium(tmp_path, "--hide-scrollbars", "--window-size=1280,2400", f"--screenshot={png}", html_path.as_uri())
    return np.asarray(Image.open(png).convert("RGB"))


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    store_path = root / "store"
    store = Store.open(store_path, create=True)
    specs = [s for s in table1_specs() if s.task in ("needle_lift", "vessel_dilation")]
    for spec in specs:
        record_trial(store, spec)
    report, audit = root / "report.html", root / "audit.html"
    assert run_cli("report", "--store", store_path, "--format", "html", "--out", report).exit_code == 0
    failed = next(s for s in specs if s.outcome == "failure")
    assert run_cli("audit", failed.id, "--store", store_path, "--out", audit).exit_code == 0
    return root, report, audit


def test_report_renders_tables_plots_and_thumbnails(rendered):
    root, report, _ = rendered
    found, dom = probe(report, root)
    assert found["images-total"] == 4 and found["images-decoded"] == 4  # 3 (P) + 1 (E) failed trials
    assert found["svgs-drawn"] == 2
    assert found["table-rows"] == 2  # needle_lift and vessel_dilation
    assert found["trial-rows"] == 21
    assert "reference (scripted baseline)" in dom and "60 % (6/10)" in dom
    pixels = screenshot(report, root, "report.png")
    bar_blue = np.all(np.abs(pixels.astype(int) - (0x6C, 0x8E, 0xBF)) < 12, axis=-1)
    frame_red = np.all(np.abs(pixels.astype(int) - (200, 0, 30)) < 12, axis=-1)
    assert bar_blue.sum() > 2000, "success-rate bars not visible in the screenshot"
    assert frame_red.sum() > 4 * 1000, "failed-trial thumbnails not visible in the screenshot"


def test_audit_renders_sections_and_key_frame(rendered):
    root, _, audit = rendered
    found, dom = probe(audit, root)
    assert found["images-total"] == 2 and found["images-decoded"] == 2  # colour and segmentation of the key frame
    for section in ("identity", "criteria", "timeline", "frames", "outcome", "annotations", "integrity"):
        assert f'id="{section}"' in dom
    assert dom.count("<tr") > 20  # identity, timeline, outcome rows
    pixels = screenshot(audit, root, "audit.png")
    assert (pixels.reshape(-1, 3) != pixels[0, 0]).any(axis=1).mean() > 0.05  # not a blank page
