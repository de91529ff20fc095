"""Every documented exit code is what the process really returns: 0 ok, 1 a check failed,
2 usage or input error, 130 interrupted. Each command runs as a real subprocess."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from terminal_signals import sigint_at_default
from trial_helpers import edit_response, rewrite_trial

from sufia.runner import TrialSpec, run_trial
from sufia.store.store import Store

COMMANDS = [
    ("sim", "solve"), ("sim", "render"), ("trial", "run"), ("trial", "ls"), ("trial", "show"), ("store", "reindex"),
    ("replay",), ("report",), ("audit",), ("audit", "verify"), ("audit", "annotate"), ("export",), ("import",), ("models",),
]


def sufia(*args: str, store: Path, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "SUFIA_STORE": str(store), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True, env=env,
                          timeout=timeout, cwd=cwd)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A store with one reference trial and a copy of it whose first response was edited (its file
    is consistent, with its own hash chain: only replay can tell)."""
    root = tmp_path_factory.mktemp("exit-codes")
    with Store.open(root / "store", create=True) as store:
        original = run_trial(TrialSpec(task="needle_lift", seed=1), store).id
        edited = rewrite_trial(store, original, edit_response(
            0, "Plan: look around.\n```python\ndetect_object('needle')\nprint('edited')\n```"))
    return root / "store", original, edited


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_help_is_0_and_a_bad_option_is_2(command, tmp_path):
    assert sufia(*command, "--help", store=tmp_path / "s").returncode == 0
    bad = sufia(*command, "--no-such-option", store=tmp_path / "s")
    assert bad.returncode == 2 and "No such option" in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


def test_commands_that_succeed_exit_0(recorded, tmp_path):
    store, original, _ = recorded
    for args in [("trial", "ls"), ("trial", "show", original), ("report",), ("report", "--by", "model"),
                 ("audit", "verify", original), ("audit", original, "--out", str(tmp_path / "a.md")),
                 ("export", original, "--to", "rosbag2", "--out", str(tmp_path / "bag")), ("models",)]:
        done = sufia(*args, store=store)
        assert done.returncode == 0, (args, done.stderr)
    exact = sufia("replay", original, store=store)
    assert exact.returncode == 0 and "identical" in exact.stdout, exact.stderr


def test_replay_of_an_altered_recording_exits_1(recorded):
    store, _, edited = recorded
    done = sufia("replay", edited, store=store)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "first divergence: llm_response #0" in " ".join(done.stdout.split())  # the terminal may wrap it


def test_audit_verify_of_a_tampered_file_exits_1(recorded, tmp_path):
    import shutil

    store, original, _ = recorded
    copy = tmp_path / "store"
    shutil.copytree(store, copy)
    path = copy / "trials" / f"{original}.mcap"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    done = sufia("audit", "verify", original, store=copy)
    assert done.returncode == 1, done.stdout + done.stderr


def test_bad_input_exits_2_with_one_line(recorded):
    store, _, _ = recorded
    for args in [("trial", "show", "no-such-trial"), ("replay", "no-such-trial"), ("audit", "verify", "no-such-trial"),
                 ("report", "--by", "nonsense"), ("export", "no-such-trial", "--to", "rosbag2", "--out", "x"),
                 ("trial", "run", "--task", "suturing"), ("sim", "solve", "--task", "suturing")]:
        done = sufia(*args, store=store)
        assert done.returncode == 2 and "Traceback" not in done.stderr, (args, done.stderr)


def _batch_interrupted_when(store: Path, ready, poll_s: float) -> tuple[int, str]:
    """(exit code, stderr) of `trial run --trials 5` into ``store``, sent one SIGINT once ``ready()``."""
    env = {**os.environ, "SUFIA_STORE": str(store), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    process = subprocess.Popen([sys.executable, "-m", "sufia.cli", "trial", "run", "--trials", "5", "--format", "json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=sigint_at_default)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not ready():
            time.sleep(poll_s)
        process.send_signal(signal.SIGINT)
        _out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    return process.returncode, err


def test_ctrl_c_as_a_trial_starts_exits_130_and_lists_every_file_it_left(tmp_path):
    """A Ctrl-C that falls while a trial's recorder opens (its file made, its index row not yet written)
    once left a file that `trial ls` did not list; every file a batch leaves is listed."""
    store = tmp_path / "store"
    # as soon as the first file is there: mostly while its recorder opens
    returncode, err = _batch_interrupted_when(store, lambda: bool(list((store / "trials").glob("*.mcap"))), poll_s=0.01)
    assert returncode == 130, err
    files = {path.stem for path in (store / "trials").glob("*.mcap")}
    listed = sufia("trial", "ls", "--format", "json", store=store)
    assert listed.returncode == 0, listed.stderr
    assert files and {trial["id"] for trial in json.loads(listed.stdout)["trials"]} == files


def _trial_in_progress(store: Path) -> bool:
    """Whether the store's index lists a trial whose recorder is open (read-only, beside the writer)."""
    index = store / "index.sqlite"
    if not index.exists():
        return False
    try:
        with sqlite3.connect(f"file:{index}?mode=ro", uri=True) as db:
            return db.execute("SELECT count(*) FROM trials WHERE outcome = 'incomplete'").fetchone()[0] > 0
    except sqlite3.OperationalError:  # not made yet (no table), or locked for a moment
        return False


def test_ctrl_c_in_a_batch_exits_130_and_keeps_what_was_recorded(tmp_path):
    store = tmp_path / "store"
    # Inside the first trial: its recorder has indexed it as in progress, and it runs on for some 0.4 s
    # (a fixed second after its file appeared once let it finish, and the signal fell between trials).
    returncode, err = _batch_interrupted_when(store, lambda: _trial_in_progress(store), poll_s=0.02)
    assert returncode == 130, err
    assert "Traceback" not in err
    listed = sufia("trial", "ls", "--format", "json", store=store)
    assert listed.returncode == 0 and '"interrupted"' in listed.stdout
