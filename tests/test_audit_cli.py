"""``sufia audit``: the review (html and md), annotate, verify — all three CLI forms, on real trial files."""

import json
import os
import sqlite3
import subprocess
import sys

import pytest
from report_trials import TrialSpec, record_trial, run_cli

from sufia.reports.audit import build_audit
from sufia.store.store import Store

FAILED = TrialSpec("audit-fail", "needle_lift", "gpt-4", 7, outcome="failure", reason="grasp lost during lift",
                   llm_calls=2, errors=1, planning_steps=4, variant="N2", extra_events=("verify_mismatch", "perturbation"))
PASSED = TrialSpec("audit-ok", "needle_lift", "reference", 3, planning_steps=6, variant="N1")
NO_FRAMES = TrialSpec("audit-noframes", "needle_lift", "gpt-4", 4, frames=False)


@pytest.fixture
def store_path(tmp_path):
    path = tmp_path / "store"
    store = Store.open(path, create=True)
    for spec in (FAILED, PASSED, NO_FRAMES):
        record_trial(store, spec)
    return path


def test_audit_html_holds_every_section(store_path, tmp_path):
    out = tmp_path / "audit.html"
    result = run_cli("audit", FAILED.id, "--store", store_path, "--out", out)
    assert result.exit_code == 0, result.message
    html = out.read_text()
    for needle in ("fp_test123", "test-host", "tester", "mujoco 4.0.1", "sim-segmentation", FAILED.header().scene_sha256,
                   FAILED.header().prompt.template_sha256, "Pick up the needle and lift it.", "You control a dVRK arm.",
                   "detect_object", "verify_mismatch during trial", "perturbation during trial", "Traceback: ReachError",
                   "grasp lost during lift", "execution (rule 6: reason describes a physical failure)", "OK"):
        assert needle in html, needle
    assert html.count('class="keyframe"') == 1  # one perception query, one key frame
    assert html.count("<tr class=\"entry-") == len(build_audit(Store.open(store_path), FAILED.id).timeline)
    assert "output of call 0" in html  # the second prompt's new user message


def test_audit_markdown_writes_frames_beside_it(store_path, tmp_path):
    out = tmp_path / "review" / "audit.md"
    result = run_cli("audit", "review", FAILED.id, "--store", store_path, "--out", out)
    assert result.exit_code == 0, result.message
    text = out.read_text()
    assert "## 7. Integrity" in text and "**OK**" in text
    assert "![frame 0](audit_frames/frame_00000.png)" in text
    assert (tmp_path / "review" / "audit_frames" / "frame_00000.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    no_frames = run_cli("audit", NO_FRAMES.id, "--store", store_path)  # to stdout, no frames: said so
    assert no_frames.exit_code == 0 and "No camera frame was recorded at a perception query." in no_frames.stdout


def test_audit_shows_annotations_and_their_effect(store_path, tmp_path):
    for verdict, reviewer in (("planning", "dr-a"), ("confirmed", "dr-b")):
        result = run_cli("audit", "annotate", FAILED.id, "--store", store_path, "--reviewer", reviewer,
                         "--verdict", verdict, "--reason", f"{reviewer} looked at the key frame", "--format", "json")
        assert result.exit_code == 0, result.message
        assert json.loads(result.stdout)["reviewer"] == reviewer
    out = tmp_path / "a.html"
    run_cli("audit", FAILED.id, "--store", store_path, "--out", out)
    html = out.read_text()
    assert "dr-a looked at the key frame" in html and "(superseded)" in html and "(in force)" in html
    # "confirmed" keeps the automatic classification, superseding dr-a's "planning"
    assert '<td class="left" id="classification">execution (latest annotation by dr-b)</td>' in html


def test_verify_ok_then_flipped_byte_then_edited_index_row(store_path):
    ok = run_cli("audit", "verify", PASSED.id, "--store", store_path)
    assert ok.exit_code == 0 and f"{PASSED.id}: OK" in ok.stdout

    trial_file = store_path / "trials" / f"{FAILED.id}.mcap"
    data = bytearray(trial_file.read_bytes())
    data[len(data) // 2] ^= 0x01
    trial_file.write_bytes(bytes(data))
    flipped = run_cli("audit", "verify", FAILED.id, "--store", store_path, "--format", "json")
    assert flipped.exit_code == 1 and FAILED.id in flipped.message
    document = json.loads(flipped.stdout)
    assert document["ok"] is False
    assert "file_sha256" in {d["what"] for d in document["trials"][FAILED.id]["differences"]}

    with sqlite3.connect(store_path / "index.sqlite") as db:
        db.execute("UPDATE trials SET planning_steps = 5 WHERE id = ?", (PASSED.id,))
    edited = run_cli("audit", "verify", PASSED.id, "--store", store_path)
    assert edited.exit_code == 1
    assert "index.planning_steps: recorded 5, found 6" in edited.stdout

    everything = run_cli("audit", "verify", "--all", "--store", store_path, "--format", "json")
    assert everything.exit_code == 1
    verdicts = {tid: r["ok"] for tid, r in json.loads(everything.stdout)["trials"].items()}
    assert verdicts == {FAILED.id: False, PASSED.id: False, NO_FRAMES.id: True}


def test_audit_of_tampered_trial_says_mismatch(store_path, tmp_path):
    with sqlite3.connect(store_path / "index.sqlite") as db:
        db.execute("UPDATE trials SET outcome = 'success', success = 1 WHERE id = ?", (FAILED.id,))
    out = tmp_path / "audit.html"
    assert run_cli("audit", FAILED.id, "--store", store_path, "--out", out).exit_code == 0
    html = out.read_text()
    assert "MISMATCH" in html and '<td class="left bad">index.outcome</td>' in html


def test_options_may_come_before_the_trial_id_or_subcommand(store_path):
    assert f"{PASSED.id}: OK" in run_cli("audit", "--store", store_path, "verify", PASSED.id).stdout
    review = run_cli("audit", "--store", store_path, PASSED.id)
    assert review.exit_code == 0 and f"# Audit of trial {PASSED.id}" in review.stdout
    note = run_cli("audit", "--store", store_path, "annotate", PASSED.id, "--reviewer", "dr-a", "--verdict", "confirmed",
                   "--reason", "verify the annotate path")  # "verify" inside a value is not a subcommand
    assert note.exit_code == 0 and "annotation 0" in note.stdout
    assert "review" in run_cli("audit", "--help").stdout


def test_real_process_exit_codes_and_messages(store_path):
    env = {**os.environ, "SUFIA_STORE": str(store_path)}

    def sufia(*args):
        return subprocess.run([sys.executable, "-c", "from sufia.cli.main import main; main()", *args], capture_output=True, text=True, env=env,
                              timeout=120)

    assert sufia("audit", "verify", PASSED.id).returncode == 0
    unknown = sufia("audit", "nope-123")
    assert unknown.returncode == 2 and "nope-123" in unknown.stderr
    both = sufia("audit", "verify", PASSED.id, "--all")
    assert both.returncode == 2 and "--all" in both.stderr
    bad_out = sufia("audit", PASSED.id, "--out", "audit.pdf")
    assert bad_out.returncode == 2 and "audit.pdf" in bad_out.stderr


def test_signed_manifest_is_checked(tmp_path, monkeypatch):
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    key_file = tmp_path / "signing.pem"
    key_file.write_bytes(Ed25519PrivateKey.generate().private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
    monkeypatch.setenv("SUFIA_SIGNING_KEY", str(key_file))
    path = tmp_path / "signed-store"
    record_trial(Store.open(path, create=True), PASSED)
    ok = run_cli("audit", "verify", PASSED.id, "--store", path)
    assert ok.exit_code == 0 and f"{PASSED.id}: OK (signature valid)" in ok.stdout
    manifest = path / "trials" / f"{PASSED.id}.manifest.json"
    document = json.loads(manifest.read_text())
    document["manifest"]["chain_head"] = "0" * 64
    manifest.write_text(json.dumps(document))
    forged = run_cli("audit", "verify", PASSED.id, "--store", path)
    assert forged.exit_code == 1 and "manifest.chain_head" in forged.stdout and "signature" in forged.stdout


def test_audit_is_deterministic(store_path, tmp_path):
    first, second = tmp_path / "1.html", tmp_path / "2.html"
    run_cli("audit", FAILED.id, "--store", store_path, "--out", first)
    run_cli("audit", FAILED.id, "--store", store_path, "--out", second)
    assert first.read_bytes() == second.read_bytes()
    assert 'href="#frame-0"' in first.read_text() and 'id="frame-0"' in first.read_text()


def test_audit_of_a_cut_off_file_shows_what_it_holds(store_path, tmp_path):
    trial_file = store_path / "trials" / f"{FAILED.id}.mcap"
    data = trial_file.read_bytes()
    trial_file.write_bytes(data[: int(len(data) * 0.3)])  # as if the machine died mid-trial (before the outcome)
    out = tmp_path / "cut.html"
    result = run_cli("audit", FAILED.id, "--store", store_path, "--out", out)
    assert result.exit_code == 0, result.message
    html = out.read_text()
    assert "No outcome was recorded: the trial did not finish." in html
    assert "MISMATCH" in html and "LLM request #0" in html  # what was written before the cut is shown
    assert run_cli("audit", "verify", FAILED.id, "--store", store_path).exit_code == 1


def test_imported_recording_is_audited_and_labelled(store_path, tmp_path):
    bag = tmp_path / "bag"
    assert run_cli("export", PASSED.id, "--store", store_path, "--to", "rosbag2", "--out", bag).exit_code == 0
    imported = run_cli("import", bag, "--store", store_path, "--format", "json")
    assert imported.exit_code == 0, imported.message
    (trial,) = json.loads(imported.stdout)["trials"]
    out = tmp_path / "imported.html"
    assert run_cli("audit", trial["id"], "--store", store_path, "--out", out).exit_code == 0
    html = out.read_text()
    assert "Imported from" in html and str(bag) in html and "not replayable" in html
    assert run_cli("audit", "verify", trial["id"], "--store", store_path).exit_code == 0
    report = json.loads(run_cli("report", "--store", store_path, "--format", "json").stdout)
    row = next(t for t in report["trials"] if t["id"] == trial["id"])
    assert row["model"].endswith("(imported recording)") and row["classification"] == "excluded"
