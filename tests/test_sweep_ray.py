"""`sufia sweep run --executor ray` on a real local Ray instance: a worker killed mid-trial is retried
and its cell recorded once; the trial cut short stays as an incomplete file."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from sufia.store.store import Store

ray = pytest.importorskip("ray", reason="ray is in the [test] extra")


@pytest.fixture(scope="module")
def ray_address():
    """One local Ray instance (2 CPUs) for this module, stopped after it (not left idling beside the rest of
    a worker's tests); sweeps in subprocesses join it by its address."""
    context = ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield context.address_info["gcs_address"]
    finally:
        ray.shutdown()


def _parent_pid(pid: int) -> int:
    # /proc/PID/stat: "pid (comm) state ppid ..."; comm may hold spaces, so split after its ')'.
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def _is_descendant(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        pid = _parent_pid(pid)
    return False


def _running_sweep_cell_pids() -> list[int]:
    """Workers of this test's Ray instance running a sweep cell now (process title ray::sweep_cell). Ray's
    processes descend from the process that called ray.init, so a Ray sweep of another test run on the same
    machine (another xdist worker, another checkout) is never the one killed."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if (entry / "cmdline").read_bytes().startswith(b"ray::sweep_cell") and _is_descendant(int(entry.name), os.getpid()):
                    pids.append(int(entry.name))
            except (OSError, ValueError, IndexError):
                continue
    return pids


def test_worker_killed_mid_trial_is_retried_and_its_cell_recorded_once(tmp_path, ray_address):
    # One cell, so the one worker running a sweep cell is the one whose trial is under way.
    (tmp_path / "grid.toml").write_text('[sweep]\nname = "ray-grid"\ntasks = ["needle_lift"]\nseeds = [0]\n')
    store_path = tmp_path / "store"
    process = subprocess.Popen([sys.executable, "-m", "sufia.cli", "sweep", "run", "grid.toml", "--executor", "ray",
                                "--ray-address", ray_address, "--store", str(store_path), "--format", "json"],
                               cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "MUJOCO_GL": "egl"})
    killed = None
    deadline = time.monotonic() + 240
    while killed is None and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
        try:  # a trial of the sweep is under way (its index row says incomplete): kill the worker running it
            with sqlite3.connect(f"file:{store_path / 'index.sqlite'}?mode=ro", uri=True) as db:
                running = db.execute("SELECT count(*) FROM trials WHERE sweep_id IS NOT NULL AND status = 'incomplete'").fetchone()[0]
        except sqlite3.Error:
            continue
        pids = _running_sweep_cell_pids()
        if running and pids:
            killed = pids[0]
            os.kill(killed, signal.SIGKILL)
    stdout, stderr = process.communicate(timeout=300)
    assert killed is not None, f"no running sweep cell was seen to kill: {stderr[-2000:]}"
    assert process.returncode == 0, stderr[-3000:]
    document = json.loads(stdout)
    assert document["ran"] == 1 and document["outcomes"] == {"success": 1} and document["incomplete_cells"] == 0
    with Store.open(store_path) as store:
        (sweep,) = store.index.sweeps()
        rows = store.index.sweep_cells(sweep["id"])
    (result,) = document["results"]
    complete = Counter(r["cell_key"] for r in rows if r["status"] == "complete")
    assert complete == Counter({result["cell"]: 1})  # retried by Ray, recorded once
    # The attempt that died with its worker stays as an incomplete trial of the same cell.
    assert [(r["status"], r["cell_key"]) for r in rows if r["id"] != result["trial_id"]] == [("incomplete", result["cell"])]


def test_ray_workers_rasterize_on_their_tasks_cpu_unless_the_environment_says(monkeypatch):
    from sufia.sweep.ray_executor import CPUS_PER_TRIAL, job_runtime_env

    # One CPU a trial, as a local pool worker with a CPU of its own: llvmpipe starts no rasterizer threads.
    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    assert CPUS_PER_TRIAL == 1 and job_runtime_env()["env_vars"]["LP_NUM_THREADS"] == "0"
    monkeypatch.setenv("LP_NUM_THREADS", "4")
    assert job_runtime_env()["env_vars"]["LP_NUM_THREADS"] == "4"
