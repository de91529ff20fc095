"""Trial files written by earlier releases keep opening, verifying and replaying.

fixtures/trials/v0.1.0/ is a store without its index: one reference trial of each task (and a colour-perception N4 lift)
recorded by sufia 0.1.0 before any later change. A format or behaviour change that breaks them is
caught here, through the CLI a user runs."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sufia.store.provenance import floating_point_platform

LEGACY = Path(__file__).resolve().parent.parent / "fixtures" / "trials" / "v0.1.0"
LEGACY_IDS = sorted(p.stem for p in (LEGACY / "trials").glob("*.mcap"))

# Bit-exact replay holds on the kind of machine a file was recorded on: numerical kernels are chosen by
# CPU (OpenBLAS's and numpy's small matrix products), and their last bits differ. These files were
# recorded, and replayed exactly by every session until 2026-12-22, on x86_64 machines with AVX-512.
# On an AVX2-only one (AMD EPYC, 2026-12-22) every one diverges at its first record, the initial
# state, by one ulp in one joint angle (and, with the recorded initial state restored, in the physics
# by 0.32 s). Files recorded since then carry their platform (versions["platform"]) and a replay on
# another one says so first; these predate it, so the exact-replay checks run only on AVX-512.
RECORDING_PLATFORM_HERE = "AVX512F" in floating_point_platform().split()
on_the_recording_platform = pytest.mark.skipif(
    not RECORDING_PLATFORM_HERE,
    reason=f"0.1.0 files were recorded on x86_64 with AVX-512; this machine is {floating_point_platform()}: "
           "its floating point differs, so they cannot replay bit for bit here",
)


def sufia(*args: str, store: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "SUFIA_STORE": str(store), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.fixture(scope="module")
def legacy_store(tmp_path_factory) -> Path:
    """A store holding copies of the legacy files, indexed by reindex as a user would do."""
    store = tmp_path_factory.mktemp("legacy") / "store"
    shutil.copytree(LEGACY, store)
    done = sufia("store", "reindex", store=store)
    assert done.returncode == 0, done.stderr
    return store


def test_there_are_legacy_files_of_every_task():
    assert len(LEGACY_IDS) == 5


def test_legacy_files_are_listed_and_verified(legacy_store):
    listed = sufia("trial", "ls", "--format", "json", store=legacy_store)
    assert listed.returncode == 0, listed.stderr
    trials = json.loads(listed.stdout)["trials"]
    assert sorted(t["id"] for t in trials) == LEGACY_IDS
    assert {t["task"] for t in trials} == {"needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion"}
    assert all(t["outcome"] == "success" for t in trials)
    # Recorded before stores had ledgers: each is verified by its own v1 hash chain, never adopted into one.
    # One file by its id, then every file in one --all process (the same check, one line per trial).
    verified = sufia("audit", "verify", LEGACY_IDS[0], store=legacy_store)
    assert verified.returncode == 0, verified.stdout + verified.stderr
    assert f"{LEGACY_IDS[0]}: OK (legacy: not in a ledger)" in verified.stdout, verified.stdout
    everything = sufia("audit", "verify", "--all", store=legacy_store)
    assert everything.returncode == 0, everything.stdout + everything.stderr
    for trial_id in LEGACY_IDS:
        assert f"{trial_id}: OK (legacy: not in a ledger)" in everything.stdout, everything.stdout
    assert not (legacy_store / "ledger.jsonl").exists()  # neither reindex nor verify writes the ledger


def test_a_legacy_file_edited_after_the_fact_still_fails_its_own_chain(legacy_store, tmp_path):
    store = tmp_path / "store"
    shutil.copytree(legacy_store, store)
    trial_id = LEGACY_IDS[0]
    path = store / "trials" / f"{trial_id}.mcap"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    verified = sufia("audit", "verify", trial_id, store=store)
    assert verified.returncode == 1 and f"{trial_id}: file_sha256" in verified.stdout, verified.stdout


# The vessel reference trial's grasp (jaws across the wall) first touches the wall with a contact
# normal off the closing axis; the antipodal rule waits for the squeeze to settle it, so the grasp
# engages a few milliseconds after 0.1.0's did. The other files' grasps engage at the same step.
LATER_GRASP = {"20261215T210840218567Z-6b0d1700": "grasp: PSM1 grasped vessel_rim"}
RULE_CHANGE = "software change: recorded with grasp rule two-jaw-contact-weld/0, replaying with grasp rule antipodal-weld/2"


@pytest.mark.parametrize("trial_id", LEGACY_IDS)
def test_legacy_files_replay_on_any_platform_and_report_what_they_find(legacy_store, trial_id):
    """Whatever the machine: each file replays to its end, names the grasp-rule change first, and exits 0
    exactly when it is identical, else 1 with the first divergence named."""
    replayed = sufia("replay", trial_id, "--format", "json", store=legacy_store)
    (report,) = json.loads(replayed.stdout)["replays"]
    assert report["warnings"][0] == RULE_CHANGE
    assert report["replay_outcome"] in {"success", "failure", "transferred"} and report["replay_id"]
    if report["identical"]:
        assert replayed.returncode == 0 and report["divergence"] is None, replayed.stdout + replayed.stderr
    else:
        assert replayed.returncode == 1, replayed.stdout + replayed.stderr
        divergence = report["divergence"]
        assert divergence["stream"] and divergence["field"] and divergence["description"].startswith("first divergence")


@on_the_recording_platform
@pytest.mark.parametrize("trial_id", LEGACY_IDS)
def test_legacy_files_replay_exactly_or_diverge_at_the_grasp_after_naming_the_rule_change(legacy_store, trial_id):
    """0.1.0 welded on any two-jaw contact. Replay names that software change first; then each file
    is identical, or (the vessel trial) diverges exactly at its recorded grasp and still succeeds."""
    replayed = sufia("replay", trial_id, "--format", "json", store=legacy_store)
    (report,) = json.loads(replayed.stdout)["replays"]
    assert report["warnings"][0] == RULE_CHANGE
    if trial_id in LATER_GRASP:
        assert replayed.returncode == 1, replayed.stdout + replayed.stderr
        divergence = report["divergence"]
        assert (divergence["stream"], divergence["index"], divergence["field"]) == ("event", 0, "<record>")
        assert (divergence["recorded"], divergence["replayed"]) == (LATER_GRASP[trial_id], "<absent>")
        assert report["replay_outcome"] == report["original_outcome"] == "success"
        return
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    assert report["identical"] is True and report["divergence"] is None
    text = sufia("replay", trial_id, store=legacy_store)
    assert text.returncode == 0, text.stdout + text.stderr
    said = " ".join(text.stderr.split())  # the console wraps long lines
    assert RULE_CHANGE in said and text.stdout.rstrip().endswith("identical")

TURNED = LEGACY.parent / "v0.1.0-turned-grasp"
TURNED_ID = "20261215T213345146864Z-5bea2545"


@on_the_recording_platform
def test_a_legacy_grasp_the_new_rule_refuses_diverges_at_that_grasp_after_naming_the_rule_change(tmp_path):
    """Recorded by 0.1.0's code: a plan that turned the jaws 90 degrees (closing along the wire) and
    lifted the needle, which the two-jaw-contact weld held. The antipodal rule refuses that grasp,
    so the exact replay names the grasp-rule change first, then diverges at the recorded grasp."""
    store = tmp_path / "store"
    shutil.copytree(TURNED, store)
    assert sufia("store", "reindex", store=store).returncode == 0
    replayed = sufia("replay", TURNED_ID, "--format", "json", store=store)
    assert replayed.returncode == 1, replayed.stdout + replayed.stderr
    (report,) = json.loads(replayed.stdout)["replays"]
    assert report["warnings"][0] == RULE_CHANGE
    divergence = report["divergence"]
    assert (divergence["stream"], divergence["index"], divergence["field"]) == ("event", 0, "<record>")
    assert (divergence["recorded"], divergence["replayed"]) == ("grasp: PSM1 grasped needle", "<absent>")
    assert (report["original_outcome"], report["replay_outcome"]) == ("success", "failure")
