"""`sufia sweep plan|run` as a user runs them: real processes, real trials, a real SIGKILL, exit codes."""

import contextlib
import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections import Counter

import pytest
from terminal_signals import sigint_at_default

from sufia.store.store import Store

LIFT_GRID = """
[sweep]
name = "lift-grid"
tasks = ["needle_lift"]
variants = ["N1", "N2"]
seeds = [0, 1]
models = ["reference"]
perception = ["sim-segmentation"]
"""


def _sufia(*args, cwd, env=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "MUJOCO_GL": "egl", **(env or {})})


def _complete_per_cell(store_path, sweep_id):
    with Store.open(store_path) as store:
        rows = store.index.sweep_cells(sweep_id)
    return Counter(r["cell_key"] for r in rows if r["status"] == "complete" and r["outcome"] == "success"), rows


def _plan_with_nothing_run(tmp_path, store_path):
    """lift.toml's plan, after checking that `sweep status` sees no cell run and creates no store."""
    plan = json.loads(_sufia("sweep", "plan", "lift.toml", "--format", "json", cwd=tmp_path).stdout)
    before = _sufia("sweep", "status", "lift.toml", "--store", str(store_path), "--format", "json", cwd=tmp_path)
    assert before.returncode == 1, before.stderr
    assert json.loads(before.stdout)["states"] == {"not run": len(plan["cells"])} and not store_path.exists()
    return plan


def test_plan_lists_every_cell_of_the_grid(tmp_path):
    (tmp_path / "lift.toml").write_text(LIFT_GRID)
    done = _sufia("sweep", "plan", "lift.toml", "--format", "json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    plan = json.loads(done.stdout)
    assert plan["count"] == 4 == len(plan["cells"]) == len({c["key"] for c in plan["cells"]})
    assert sorted((c["variant"], c["seed"]) for c in plan["cells"]) == [("N1", 0), ("N1", 1), ("N2", 0), ("N2", 1)]
    assert plan["id"].startswith("lift-grid-")
    # The plan is a function of the file's grid: the same grid written otherwise is the same sweep.
    (tmp_path / "again.toml").write_text(LIFT_GRID.replace('seeds = [0, 1]', 'seeds = [0, 1]\nrepeats = 1\nsurgeon = ["scripted"]'))
    again = json.loads(_sufia("sweep", "plan", "again.toml", "--format", "json", cwd=tmp_path).stdout)
    assert again["id"] == plan["id"] and [c["key"] for c in again["cells"]] == [c["key"] for c in plan["cells"]]
    # Every axis is a list: models × perception × perturbation sets × repeats multiply.
    (tmp_path / "wide.toml").write_text(LIFT_GRID.replace('models = ["reference"]', 'models = ["reference"]\nrepeats = 2\n'
                                        'perturbations = [[], [{kind = "hide_object", object = "needle"}]]')
                                        .replace('perception = ["sim-segmentation"]', 'perception = ["sim-segmentation", "color"]'))
    wide = json.loads(_sufia("sweep", "plan", "wide.toml", "--format", "json", cwd=tmp_path).stdout)
    assert wide["count"] == 4 * 2 * 2 * 2 and wide["id"] != plan["id"]


@pytest.mark.parametrize(("text", "expected"), [
    (LIFT_GRID.replace("seeds", "sedes"), "unknown key sweep.sedes"),
    (LIFT_GRID.replace('"N2"', '"N9"'), "unknown variant for task needle_lift 'N9'"),
    (LIFT_GRID.replace('tasks = ["needle_lift"]', 'tasks = []'), "tasks must be a non-empty list"),
    (LIFT_GRID.replace('[sweep]', '[sweep'), "is not valid TOML"),
])
def test_bad_sweep_file_is_exit_2_naming_the_problem(tmp_path, text, expected):
    (tmp_path / "bad.toml").write_text(text)
    for args in (("plan",), ("status", "--store", str(tmp_path / "store")), ("run", "--store", str(tmp_path / "store"))):
        done = _sufia("sweep", args[0], "bad.toml", *args[1:], cwd=tmp_path)
        assert done.returncode == 2 and expected in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not (tmp_path / "store").exists()  # nothing recorded


def test_sweep_killed_with_sigkill_resumes_with_each_cell_once(tmp_path):
    # Three cells on two worker processes; SIGKILL reaches the driver alone (its workers die with it).
    (tmp_path / "lift.toml").write_text(LIFT_GRID.replace('variants = ["N1", "N2"]', 'variants = ["N1"]')
                                        .replace("seeds = [0, 1]", "seeds = [0, 1, 2]"))
    store_path = tmp_path / "store"
    plan = _plan_with_nothing_run(tmp_path, store_path)
    process = subprocess.Popen([sys.executable, "-m", "sufia.cli", "sweep", "run", "lift.toml", "--store", str(store_path),
                                "--format", "json", "--workers", "2"], cwd=tmp_path, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, env={**os.environ, "MUJOCO_GL": "egl"}, start_new_session=True)
    deadline = time.monotonic() + 300
    try:  # kill it once one cell is recorded complete and the next trial is under way
        while time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.2)
            try:
                with sqlite3.connect(f"file:{store_path / 'index.sqlite'}?mode=ro", uri=True) as db:
                    states = [r[0] for r in db.execute("SELECT status FROM trials WHERE sweep_id = ?", (plan["id"],))]
            except sqlite3.Error:
                continue
            if "complete" in states and "incomplete" in states:
                break
        assert process.poll() is None, "the sweep ended before it could be killed"
        os.kill(process.pid, signal.SIGKILL)
        process.communicate(timeout=60)  # workers outliving their driver would hold its stdout open
        assert process.returncode == -signal.SIGKILL
        time.sleep(3)  # a worker that outlived its driver would go on recording here
        before, _rows = _complete_per_cell(store_path, plan["id"])
        time.sleep(3)
        assert _complete_per_cell(store_path, plan["id"])[0] == before, "workers went on after their driver died"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)  # anything left of the group (nothing, when the test passes)
    assert 1 <= sum(before.values()) < 3

    resumed = _sufia("sweep", "run", "lift.toml", "--store", str(store_path), "--format", "json", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    document = json.loads(resumed.stdout)
    assert document["skipped"] == sum(before.values()) and document["skipped"] + document["ran"] == 3
    assert document["incomplete_cells"] == 0 and sorted(r["cell"] for r in document["results"]) == sorted(c["key"] for c in plan["cells"])
    after, rows = _complete_per_cell(store_path, plan["id"])
    assert after == Counter({c["key"]: 1 for c in plan["cells"]})  # exactly the planned cells, each once
    assert any(r["status"] == "incomplete" for r in rows)  # the trial cut by the kill stays, as evidence
    # Run again: nothing left to do.
    again = _sufia("sweep", "run", "lift.toml", "--store", str(store_path), "--format", "json", cwd=tmp_path)
    assert again.returncode == 0 and json.loads(again.stdout)["ran"] == 0
    with Store.open(store_path) as store:
        assert [s["id"] for s in store.index.sweeps()] == [plan["id"]]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cell_ended_by_the_infrastructure_is_exit_1_and_runs_again(tmp_path):
    # An LLM endpoint that refuses connections: that trial's outcome is 'error', which completes no cell.
    registry = tmp_path / "models.toml"
    registry.write_text(f'[models.unreachable]\nprovider = "openai"\nbase_url = "http://127.0.0.1:{_free_port()}/v1"\n'
                        'model_id = "unreachable"\napi_key_env = "SUFIA_TEST_KEY"\nmax_attempts = 1\ntimeout_s = 5\n')
    env = {"SUFIA_MODELS": str(registry), "SUFIA_TEST_KEY": "test-key"}
    (tmp_path / "two.toml").write_text('[sweep]\nname = "two"\ntasks = ["needle_lift"]\nseeds = [3]\n'
                                       'models = ["reference", "unreachable"]\n')
    args = ("sweep", "run", "two.toml", "--store", str(tmp_path / "store"), "--format", "json", "--workers", "2")
    first = _sufia(*args, cwd=tmp_path, env=env)
    assert first.returncode == 1, first.stderr
    document = json.loads(first.stdout)
    assert document["outcomes"] == {"success": 1, "error": 1} and document["incomplete_cells"] == 1
    assert "run the same command again" in first.stderr
    second = _sufia(*args, cwd=tmp_path, env=env)
    assert second.returncode == 1 and json.loads(second.stdout)["skipped"] == 1 and json.loads(second.stdout)["ran"] == 1


def test_replay_sweep_replays_the_selected_trials_with_new_components_once(tmp_path):
    store_path = tmp_path / "store"
    recorded = _sufia("trial", "run", "--task", "needle_lift", "--seed", "4", "--store", str(store_path), "--format", "json", cwd=tmp_path)
    assert recorded.returncode == 0, recorded.stderr
    (original,) = [t["id"] for t in json.loads(recorded.stdout)["trials"]]
    (tmp_path / "replays.toml").write_text('[sweep]\nname = "replays"\nreplay = {task = "needle_lift", model = "reference"}\n'
                                           'perception = ["color"]\n')
    args = ("sweep", "run", "replays.toml", "--store", str(store_path), "--format", "json")
    first = _sufia(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    (result,) = json.loads(first.stdout)["results"]
    assert result["replay_of"] == original
    with Store.open(store_path) as store:
        replayed = store.get(result["trial_id"])
        assert replayed.parent_id == original and replayed.perception == "color"
        assert store.index_row(replayed.id)["sweep_id"] == json.loads(first.stdout)["sweep"]["id"]
    # Replays are not originals: a re-run selects the same one trial and finds its cell complete.
    again = _sufia(*args, cwd=tmp_path)
    assert again.returncode == 0 and json.loads(again.stdout)["skipped"] == 1 and json.loads(again.stdout)["ran"] == 0
    # Axes a replay takes from its original are refused, naming the key.
    (tmp_path / "bad.toml").write_text('[sweep]\nname = "bad"\nreplay = {task = "needle_lift"}\nseeds = [1]\n')
    bad = _sufia("sweep", "plan", "bad.toml", "--store", str(store_path), cwd=tmp_path)
    assert bad.returncode == 2 and "leave sweep.seeds out" in bad.stderr


def test_ctrl_c_exits_130_and_a_rerun_finishes_each_cell_once(tmp_path):
    # Ctrl-C (SIGINT) in the first trial of a one-worker sweep: exit 130, the cut trial kept as
    # incomplete, and the same command run again completes every planned cell exactly once.
    (tmp_path / "lift.toml").write_text(LIFT_GRID.replace('variants = ["N1", "N2"]', 'variants = ["N1"]'))
    store_path = tmp_path / "store"
    plan = _plan_with_nothing_run(tmp_path, store_path)
    process = subprocess.Popen([sys.executable, "-m", "sufia.cli", "sweep", "run", "lift.toml", "--store", str(store_path),
                                "--format", "json"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env={**os.environ, "MUJOCO_GL": "egl"}, start_new_session=True,
                               preexec_fn=sigint_at_default)
    deadline = time.monotonic() + 300
    try:  # interrupt once the first trial is being recorded
        while time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.1)
            if any((store_path / "trials").glob("*.mcap")):
                break
        assert process.poll() is None, "the sweep ended before it could be interrupted"
        os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C in a terminal sends: the whole foreground group
        _stdout, stderr = process.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr, stderr
    assert sum(_complete_per_cell(store_path, plan["id"])[0].values()) < len(plan["cells"])
    cut = _sufia("sweep", "status", "lift.toml", "--store", str(store_path), "--format", "json", cwd=tmp_path)
    assert cut.returncode == 1, cut.stderr
    cut_status = json.loads(cut.stdout)
    assert cut_status["complete"] < cut_status["count"] == len(plan["cells"]), cut_status

    resumed = _sufia("sweep", "run", "lift.toml", "--store", str(store_path), "--format", "json", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert _complete_per_cell(store_path, plan["id"])[0] == Counter({c["key"]: 1 for c in plan["cells"]})
    after = _sufia("sweep", "status", "lift.toml", "--store", str(store_path), "--format", "json", cwd=tmp_path)
    assert after.returncode == 0, after.stderr
    status = json.loads(after.stdout)
    assert status["complete"] == status["count"] == len(plan["cells"]) and status["states"] == {"complete": len(plan["cells"])}
    ran = {r["cell"]: r["trial_id"] for r in json.loads(resumed.stdout)["results"]}
    assert {c["cell"]: c["trial_id"] for c in status["cells"]} == ran


def _cell_in_a_pool_worker(cell, sweep_id, store_path):
    from sufia.sweep import execute

    result = execute.run_cell(cell, sweep_id, store_path, None)
    kept = execute._pool_worker_store
    return {"result": result, "worker": os.getpid(), "kept_store": None if kept is None else id(kept[1])}


def test_a_pool_worker_keeps_its_store_for_its_cells_and_sees_cells_recorded_by_others(tmp_path):
    from sufia.cli.workers import run_in_processes
    from sufia.sweep import execute
    from sufia.sweep.plan import plan_from_table

    plan = plan_from_table({"sweep": {"name": "kept", "tasks": ["needle_lift"], "seeds": [0, 1]}}, tmp_path / "kept.toml")
    store_path = str(tmp_path / "store")
    Store.open(store_path, create=True).close()
    first, second = plan.cells

    def record_second_in_the_driver(_job, _result, finished):
        if finished == 1:  # before the worker is handed the second cell
            assert execute.run_cell(second, plan.id, store_path, None)["outcome"] == "success"
            assert execute._pool_worker_store is None  # the driver's own cells open and close the store

    a, b = run_in_processes(_cell_in_a_pool_worker, [(first, plan.id, store_path), (second, plan.id, store_path)], 1,
                            on_done=record_second_in_the_driver)
    assert a["worker"] == b["worker"] and a["kept_store"] is not None and a["kept_store"] == b["kept_store"]
    assert a["result"]["outcome"] == "success" and "already_recorded" not in a["result"]
    # The kept store reads the index afresh: the cell the driver recorded meanwhile is not run again.
    assert b["result"]["already_recorded"] and b["result"]["trial_id"] != a["result"]["trial_id"]
    complete, rows = _complete_per_cell(store_path, plan.id)
    assert complete == {first.key: 1, second.key: 1} and len(rows) == 2


def test_pool_workers_run_the_installed_sufia_not_a_checkout_in_the_working_directory(tmp_path):
    """The fork server is started as ``python -c``, which puts the working directory first on its path: a
    sufia package there (another checkout) would be what the workers import. Started with a safe path, they
    import the driver's, and the package in the working directory is never imported."""
    imported = tmp_path / "imported-from-the-working-directory"
    (tmp_path / "sufia").mkdir()
    (tmp_path / "sufia" / "__init__.py").write_text(f"open({str(imported)!r}, 'w').close()\n")
    script = os.path.join(os.path.dirname(sys.executable), "sufia")  # the console script: its path has no cwd
    run = subprocess.run([script, "trial", "run", "--trials", "2", "--workers", "2", "--store", "store",
                          "--format", "json"], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert run.returncode == 0, run.stderr
    assert [t["outcome"] for t in json.loads(run.stdout)["trials"]] == ["success", "success"]
    assert not imported.exists()
