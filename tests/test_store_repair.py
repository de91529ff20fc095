"""`sufia store repair`: a SIGKILLed real trial becomes a complete MCAP that mcap's seeking reader reads
with every message that survived; the index and the audit say it was repaired."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from sufia.store.store import Store


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True, timeout=300, **kw)


def _killed_trial(tmp_path):
    """A real needle-lift trial SIGKILLed once part of it is on disk; returns (store path, trial id)."""
    store = tmp_path / "store"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.Popen([sys.executable, "-m", "sufia.cli", "trial", "run", "--task", "needle_lift",
                             "--store", str(store), "--format", "json"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            files = list((store / "trials").glob("*.mcap")) if (store / "trials").is_dir() else []
            if files and files[0].stat().st_size > 150_000:
                break
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    (path,) = list((store / "trials").glob("*.mcap"))
    return store, path.stem


def _surviving_messages(path):
    messages = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    messages.append((record.channel_id, record.log_time, record.sequence, bytes(record.data)))
        except Exception:  # noqa: BLE001 - the cut end
            pass
    return messages


def test_sigkilled_trial_is_repaired_into_a_seekable_file_with_every_surviving_message(tmp_path):
    store_path, trial_id = _killed_trial(tmp_path)
    path = store_path / "trials" / f"{trial_id}.mcap"
    survived = _surviving_messages(path)
    assert survived
    with open(path, "rb") as f:  # before: the seeking reader has no summary to seek with, and reads nothing
        try:
            seen = sum(1 for _ in make_reader(f).iter_messages())
        except Exception:  # noqa: BLE001 - mcap raises on the missing footer
            seen = 0
        assert seen == 0
    assert json.loads(_run("store", "reindex", "--store", str(store_path), "--format", "json").stdout)["incomplete"] == [trial_id]

    result = _run("store", "repair", trial_id, "--store", str(store_path), "--format", "json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["messages"] == len(survived) and report["status"] == "repaired"

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(survived)
        got = [(m.log_time, m.sequence, bytes(m.data)) for _s, _c, m in reader.iter_messages(log_time_order=False)]
    assert got == [(t, s, d) for _c, t, s, d in survived]
    assert (store_path / report["backup"]).is_file()  # the original bytes are kept

    with Store.open(store_path) as store:
        assert store.index_row(trial_id)["status"] == "repaired"
        trial = store.read_trial(trial_id)
        assert not trial.complete and "repaired" in trial.problem
    listed = json.loads(_run("trial", "ls", "--store", str(store_path), "--format", "json").stdout)["trials"]
    assert [t["status"] for t in listed if t["id"] == trial_id] == ["repaired"]
    audit = _run("audit", trial_id, "--store", str(store_path), "--out", str(tmp_path / "audit.md"))
    assert audit.returncode == 0, audit.stderr
    assert "| File status | repaired (incomplete file rewritten by `sufia store repair`" in (tmp_path / "audit.md").read_text()

    again = _run("store", "repair", trial_id, "--store", str(store_path))
    assert again.returncode == 2 and "repaired already" in again.stderr + again.stdout
    unknown = _run("store", "repair", "no-such-trial", "--store", str(store_path))
    assert unknown.returncode == 2 and "no-such-trial" in unknown.stderr + unknown.stdout
