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

LEGACY = Path(__file__).resolve().parent.parent / "fixtures" / "trials" / "v0.1.0"
LEGACY_IDS = sorted(p.stem for p in (LEGACY / "trials").glob("*.mcap"))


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
    for trial_id in LEGACY_IDS:
        verified = sufia("audit", "verify", trial_id, store=legacy_store)
        assert verified.returncode == 0, verified.stdout + verified.stderr
        # Recorded before stores had ledgers: verified by their own v1 hash chain, never adopted into one.
        assert f"{trial_id}: OK (legacy: not in a ledger)" in verified.stdout, verified.stdout
    assert not (legacy_store / "ledger.jsonl").exists()  # reindex does not write the ledger
    everything = sufia("audit", "verify", "--all", store=legacy_store)
    assert everything.returncode == 0, everything.stdout + everything.stderr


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


@pytest.mark.parametrize("trial_id", LEGACY_IDS)
def test_legacy_files_replay_exactly(legacy_store, trial_id):
    replayed = sufia("replay", trial_id, "--format", "json", store=legacy_store)
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    assert "identical" in replayed.stdout
