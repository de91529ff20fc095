"""The CLI starts without its heavy dependencies: a command imports the simulator, perception,
plotting or LLM clients only when it runs, so `sufia --help` and `sufia trial ls` answer at once;
a trial loads none of the stacks it does not use; and workers of the pool start with the trial's
modules already imported by the fork server. Checked as behaviour (which modules a real process
has loaded), not as a timing."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import time

import pytest

from sufia.cli.workers import WORKER_PRELOAD, run_in_processes, worker_context, worker_environment

# Run the real entry point, then report the loaded modules on stderr's last line.
WRAPPER = """
import json, sys
from sufia.cli.main import main
sys.argv = ["sufia", *json.loads(sys.argv[1])]
try:
    main()
except SystemExit as exc:
    code = exc.code
else:
    code = 0
print(json.dumps({"code": code, "modules": sorted(sys.modules)}), file=sys.stderr)
"""

SIMULATION_AND_ANALYSIS = ("mujoco", "numpy", "scipy", "skimage", "cv2", "matplotlib", "openai", "anthropic", "jinja2",
                           "sufia.sim", "sufia.perception", "sufia.planner", "sufia.records")


def loaded_modules(*args: str, cwd) -> tuple[int, str, set[str]]:
    done = subprocess.run([sys.executable, "-c", WRAPPER, json.dumps(list(args))], capture_output=True, text=True,
                          cwd=cwd, timeout=60)
    report = json.loads(done.stderr.strip().splitlines()[-1])
    return report["code"], done.stdout, set(report["modules"])


def heavy(modules: set[str], names=SIMULATION_AND_ANALYSIS) -> list[str]:
    return sorted(m for m in modules if any(m == n or m.startswith(n + ".") for n in names))


def test_help_imports_neither_the_simulator_nor_the_store(tmp_path):
    code, stdout, modules = loaded_modules("--help", cwd=tmp_path)
    assert code == 0 and "trial" in stdout and "replay" in stdout
    # rich too: help is click's plain text, and the consoles are made on first use (cli/output.py); nor typer,
    # whose help cli/fast_path.py writes from a snapshot (tests/test_cli_fast_path.py checks it is typer's).
    assert heavy(modules, SIMULATION_AND_ANALYSIS + ("sqlalchemy", "pydantic", "rich", "typer", "click")) == []
    # A sub-command's help is typer's, and still needs none of the stacks.
    code, stdout, modules = loaded_modules("trial", "--help", cwd=tmp_path)
    assert code == 0 and "ls" in stdout and "typer" in modules
    assert heavy(modules, SIMULATION_AND_ANALYSIS + ("sqlalchemy", "rich")) == []


def test_trial_ls_reads_the_index_without_the_simulator(tmp_path):
    from sufia.store.store import Store

    Store.open(tmp_path / "store", create=True).close()
    code, stdout, modules = loaded_modules("trial", "ls", "--store", str(tmp_path / "store"), "--format", "json",
                                           cwd=tmp_path)
    assert code == 0 and json.loads(stdout) == {"trials": []}
    assert "sufia.store.listing" in modules  # it did read the store's index
    # A store's own SQLite index is read with sqlite3 alone (store/listing.py): no SQLAlchemy; and the command
    # line is parsed by cli/fast_path.py, so neither typer nor the pydantic it coerces parameters with.
    assert heavy(modules, SIMULATION_AND_ANALYSIS + ("sqlalchemy", "sufia.store.index", "rich", "typer", "click",
                                                    "pydantic")) == []
    # Piped, the plain table is aligned text: rich is not imported to learn that stdout is no terminal.
    code, stdout, modules = loaded_modules("trial", "ls", "--store", str(tmp_path / "store"), cwd=tmp_path)
    assert code == 0 and heavy(modules, ("rich", "typer", "pydantic")) == []


# Stacks that a scripted reference trial with the default perception never uses.
UNUSED_BY_A_REFERENCE_TRIAL = ("torch", "onnxruntime", "ray", "psycopg", "matplotlib", "openai", "anthropic", "httpx",
                               "pandas", "sklearn", "rich.markdown", "pygments", "sufia.reports", "sufia.perception.train")


def test_a_reference_trial_loads_no_stack_it_does_not_use(tmp_path):
    code, stdout, modules = loaded_modules("trial", "run", "--task", "needle_lift", "--store", str(tmp_path / "store"),
                                           "--format", "json", cwd=tmp_path)
    assert code == 0 and json.loads(stdout)["summary"]["n"] == 1
    assert "sufia.sim.workspace" in modules  # it did run a trial
    assert heavy(modules, UNUSED_BY_A_REFERENCE_TRIAL) == []


def _modules_at_job_start(name: str) -> dict:
    """In a pool worker: which preloaded modules it has before the job imports anything, and $name."""
    return {"loaded": sorted(m for m in WORKER_PRELOAD if m in sys.modules), "env": os.environ.get(name)}


@pytest.mark.skipif(worker_context().get_start_method() != "forkserver", reason="workers are spawned here")
def test_pool_workers_start_with_the_trial_modules_and_the_current_environment(monkeypatch):
    first = run_in_processes(_modules_at_job_start, [("SUFIA_POOL_PROBE",)], 1)
    assert first == [{"loaded": sorted(WORKER_PRELOAD), "env": None}]  # imported by the fork server, not the worker
    # The fork server outlives that pool; a later pool's workers see the environment as it is now.
    monkeypatch.setenv("SUFIA_POOL_PROBE", "changed after the fork server started")
    later = run_in_processes(_modules_at_job_start, [("SUFIA_POOL_PROBE",)] * 2, 2)
    assert [r["env"] for r in later] == ["changed after the fork server started"] * 2


def _first_trial_work_in_a_worker() -> dict:
    """In a pool worker, before any job: what the collector leaves alone and which prompt templates are compiled."""
    from sufia.llm import prompt

    return {"frozen": gc.get_freeze_count(), "templates": prompt._compiled.cache_info().currsize}


@pytest.mark.skipif(worker_context().get_start_method() != "forkserver", reason="workers are spawned here")
def test_pool_workers_inherit_the_preload_frozen_and_the_prompt_template_compiled():
    (worker,) = run_in_processes(_first_trial_work_in_a_worker, [()], 1)
    # The fork server's objects (its modules: far more than any worker makes before its first job) are out
    # of the collector's generations, so a worker's full collections neither walk nor copy them.
    assert worker["frozen"] > 50_000
    assert worker["templates"] == 1  # the built-in template, compiled once by the fork server


# A driver script that puts its own directory first on the path, as bench/ scripts do: a pool worker runs
# it again (as __mp_main__), so its path has that directory twice.
POOL_DRIVER = """
import importlib.metadata, json, os, sys
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

def plugin_scans_in_a_worker():
    from sufia.llm.providers import PROVIDERS
    from sufia.perception.base import PERCEPTION
    from sufia.tasks.base import TASKS

    scans = []
    real = importlib.metadata.entry_points
    importlib.metadata.entry_points = lambda **kw: scans.append(kw["group"]) or real(**kw)
    names = [sorted(registry.entries()) for registry in (TASKS, PERCEPTION, PROVIDERS)]
    return {"scans": scans, "found": all(names)}

if __name__ == "__main__":
    from sufia.cli.workers import run_in_processes, worker_context
    assert worker_context().get_start_method() == "forkserver"
    print(json.dumps(run_in_processes(plugin_scans_in_a_worker, [()], 1)))
"""


@pytest.mark.skipif(worker_context().get_start_method() != "forkserver", reason="workers are spawned here")
def test_pool_workers_find_the_plugin_scan_done_by_the_fork_server(tmp_path):
    # The fork server scans on the driver's path, which Python 3.11 does not give it (CPython gh-117378).
    (tmp_path / "driver.py").write_text(POOL_DRIVER)
    done = subprocess.run([sys.executable, str(tmp_path / "driver.py")], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == [{"scans": [], "found": True}]


def _rasterizer_threads() -> str | None:
    return os.environ.get("LP_NUM_THREADS")


def test_pool_workers_get_a_share_of_the_cpus_for_llvmpipe_unless_the_environment_says(monkeypatch):
    cpus = len(os.sched_getaffinity(0))
    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    share = cpus // 2
    assert run_in_processes(_rasterizer_threads, [()] * 2, 2) == [str(share) if share > 1 else "0"] * 2
    # A worker per CPU or more: the worker's own thread rasterizes (0), none handed to threads waiting for a core.
    assert worker_environment(cpus, {})["LP_NUM_THREADS"] == worker_environment(cpus + 3, {})["LP_NUM_THREADS"] == "0"
    assert worker_environment(1, {})["LP_NUM_THREADS"] == (str(cpus) if cpus > 1 else "0")
    monkeypatch.setenv("LP_NUM_THREADS", "3")
    assert run_in_processes(_rasterizer_threads, [()] * 2, 2) == ["3", "3"]


def test_the_code_sandbox_server_loads_no_record_models():
    # It starts once per process that runs trials (every pool worker): the pydantic records are the evaluator's.
    script = ("import sys\nfrom sufia.planner import sandbox_server\nsandbox_server._warm_up()\n"
              "print(sorted(m for m in sys.modules if m.split('.')[0] == 'pydantic' or m.startswith('sufia.records')))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env={})
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def _parent_pid(pid: int) -> int:
    return int(open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[1])


def _code_sandbox_of_a_worker() -> dict:
    """In a pool worker: who its code sandbox's server is, and what a block run there prints."""
    from sufia.planner.sandbox_confine import seccomp_status
    from sufia.planner.sandbox_process import CodeWorker
    from sufia.planner.sandbox_server import fork_server

    server = fork_server()
    with CodeWorker(require_seccomp=seccomp_status()[0]) as worker:
        stdout = worker.run("import numpy as np\nprint(np.arange(3).sum())", {}).stdout
    return {"worker": os.getpid(), "server": server.pid, "server_parent": _parent_pid(server.pid),
            "template_parent": _parent_pid(_parent_pid(server.pid)), "fork_server": _parent_pid(os.getpid()),
            "stdout": stdout}


@pytest.mark.skipif(worker_context().get_start_method() != "forkserver", reason="workers are spawned here")
def test_pool_workers_code_sandboxes_are_clones_of_one_template_and_end_with_their_worker():
    first, second = run_in_processes(_code_sandbox_of_a_worker, [()] * 2, 2)
    assert first["stdout"] == second["stdout"] == "3\n"
    # Each worker's server is its own, forked from the one template that the pool's fork server started.
    assert first["server"] != second["server"] and first["server_parent"] == second["server_parent"]
    assert first["template_parent"] == first["fork_server"] and first["server_parent"] != first["worker"]
    # The pool is gone: each clone ends with its worker (its socket closed), the template lives on.
    for server in (first["server"], second["server"]):
        for _ in range(200):  # it sees the end of its socket and exits: a moment, not a measured time
            if not os.path.exists(f"/proc/{server}"):
                break
            time.sleep(0.05)
        assert not os.path.exists(f"/proc/{server}")
    assert os.path.exists(f"/proc/{first['server_parent']}")


def _attack_in_a_pool_worker(target: str) -> dict:
    """In a pool worker, whose code sandbox's server is a clone of the pool's template: what its code
    worker is confined to (as tests/test_sandbox_confinement.py reads it), and an attack run there."""
    from pathlib import Path

    from sufia.planner.sandbox_process import CodeWorker
    from sufia.planner.sandbox_server import fork_server

    with CodeWorker(require_seccomp=True) as worker:
        first = worker.run("print(1 + 1)", {}).stdout  # the code worker starts with its first block
        pid = worker._pid
        facts = {"clone": fork_server().process is None,  # a clone of the template: no process of its own
                 "first": first, "status": Path(f"/proc/{pid}/status").read_text(),
                 "fds": len(os.listdir(f"/proc/{pid}/fd")),
                 "environ": Path(f"/proc/{pid}/environ").read_bytes().decode(errors="replace"),
                 "limits": Path(f"/proc/{pid}/limits").read_text()}
        attack = worker.run(f"import numpy as np\nnp.test(extra_argv=['--basetemp={target}', '-p', 'no:cacheprovider'])", {})
        facts["attack_ok"] = attack.ok
        facts["after"] = worker.run("print(1 + 1)", {}).stdout
    return facts


@pytest.mark.skipif(worker_context().get_start_method() != "forkserver", reason="workers are spawned here")
def test_a_template_clones_code_workers_are_confined_as_any_and_an_attack_there_writes_nothing(tmp_path, monkeypatch):
    from sufia.planner.sandbox_confine import seccomp_status

    if not seccomp_status()[0]:
        pytest.skip(f"no seccomp here: {seccomp_status()[1]}")
    monkeypatch.setenv("SUFIA_CANARY_SECRET", "canary-in-env")  # in the pool workers' environment
    target = tmp_path / "pwned"
    for facts in run_in_processes(_attack_in_a_pool_worker, [(str(target),)] * 2, 2):
        assert facts["clone"]
        assert "\nSeccomp:\t2\n" in facts["status"] and facts["fds"] == 1  # filter mode, one descriptor
        assert "canary-in-env" not in facts["environ"]
        assert {item.split("=")[0] for item in facts["environ"].split("\0") if item} <= {
            "PYTHONHASHSEED", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"}
        limits = facts["limits"].splitlines()
        assert any(line.startswith("Max processes") and line.split()[2] == "0" for line in limits)
        assert any(line.startswith("Max file size") and line.split()[3] == "0" for line in limits)
        assert facts["first"] == facts["after"] == "2\n" and not facts["attack_ok"]  # refused; it serves on
    assert not target.exists()


def test_a_report_loads_no_scipy(tmp_path):
    from sufia.store.store import Store
    from sufia.store.synthetic import StreamConfig, record_trial

    with Store.open(tmp_path / "store", create=True) as store:
        record_trial(store, "t-lift", StreamConfig(duration_s=0.6, frame_rate_hz=2.0, resolution=64), task="needle_lift")
    code, stdout, modules = loaded_modules("report", "--store", str(tmp_path / "store"), "--format", "json", cwd=tmp_path)
    assert code == 0 and json.loads(stdout)
    # The intervals and p-values are the standard library's (reports/stats.py); the tasks imported for their
    # default instructions take scipy's rotations only when they plan (tasks/plan_text.py).
    assert "sufia.reports.stats" in modules and heavy(modules, ("scipy", "skimage")) == []
