"""The Ray executor of a sweep: each cell a Ray task with its CPU request, recording into the store.

The store's trial directory must be on storage every node sees (a shared file system), and on a
cluster of several machines the index should be a database they all reach (PostgreSQL). A task
lost with its worker or node is retried once by Ray (``max_retries=1``); an exception raised by the
trial itself is not retried but comes back as the cell's result. Recording is idempotent per cell
(sufia/sweep/execute.run_cell), so a retry after the first attempt recorded the trial records
nothing twice.

Every worker of the job starts warm: the job's runtime environment names
sufia/worker_preload.warm_process as its worker_process_setup_hook, so a Ray worker imports the
trial's modules (those the local pool's fork server preloads) and does a first trial's one-time
work as it starts, before its first task, and Ray reuses it for the tasks after. The environment
variables a trial needs travel in the same job runtime environment, not per task: a task whose
runtime environment differs from the job's gets workers of its own, started when the task is
scheduled, instead of the ones Ray prestarted.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from contextlib import redirect_stdout
from typing import Any

from sufia.errors import UsageError
from sufia.store.errors import StoreIOError
from sufia.sweep.execute import CRASHED, cell_result, run_cell
from sufia.sweep.plan import Cell
from sufia.worker_preload import RASTERIZER_THREADS_ENV, rasterizer_threads

CPUS_PER_TRIAL = 1
TASK_RETRIES = 1
# Passed to every worker: the simulator's GL backend and sufia's own settings (models file, keys' names...).
FORWARDED_ENV_PREFIXES = ("SUFIA_", "MUJOCO_GL", "PYOPENGL_PLATFORM")


def job_runtime_env() -> dict[str, Any]:
    """The runtime environment of a sweep's Ray job: warm workers, with the trial's environment variables
    and llvmpipe's rasterizer threads sized to a task's CPUs, as the local pool's (unless set here)."""
    env = {k: v for k, v in os.environ.items() if k.startswith(FORWARDED_ENV_PREFIXES)}
    env[RASTERIZER_THREADS_ENV] = os.environ.get(RASTERIZER_THREADS_ENV) or rasterizer_threads(CPUS_PER_TRIAL)
    return {"env_vars": env, "worker_process_setup_hook": "sufia.worker_preload.warm_process"}


def sweep_cell(cell: Cell, sweep_id: str, store_path: str, index_url: str | None) -> dict[str, Any]:
    """The Ray task (its process title while running is ``ray::sweep_cell``)."""
    return run_cell(cell, sweep_id, store_path, index_url)


def _connect(address: str | None, num_cpus: int, runtime_env: dict[str, Any]) -> bool:
    """Connect to the cluster at ``address``, or start a local Ray instance; True when started here."""
    import ray

    if ray.is_initialized():
        return False
    try:
        if address:
            ray.init(address=address, log_to_driver=False, runtime_env=runtime_env)
            return False
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, runtime_env=runtime_env)
        return True
    except ConnectionError as exc:
        raise UsageError(f"--ray-address {address}: no Ray cluster there ({exc})") from None


def run_on_ray(cells: list[Cell], sweep_id: str, store_path: str, index_url: str | None,
               finished: Callable[[dict[str, Any]], None], *, address: str | None = None, num_cpus: int = 1) -> str | None:
    """Run ``cells`` as Ray tasks, calling ``finished(result)`` as each comes back; returns why it
    stopped early (the disk or the index failed), or None."""
    if not cells:
        return None
    try:
        import ray
    except ImportError:
        raise UsageError("--executor ray needs Ray: pip install 'sufia[ray]'") from None
    # Ray's driver prints worker deaths and its own notices on stdout: they go to stderr, where progress
    # goes, so that stdout holds only the --format json document.
    with redirect_stdout(sys.stderr):
        return _run(ray, cells, sweep_id, store_path, index_url, finished, address, num_cpus)


def _run(ray, cells, sweep_id, store_path, index_url, finished, address, num_cpus) -> str | None:
    from ray.exceptions import RayError, RayTaskError

    wanted = job_runtime_env()
    started_here = _connect(address, num_cpus, wanted)
    # Ray already started by someone else (a test, a notebook) with another job environment: this
    # sweep's tasks carry the one they need, and get workers of their own.
    job_env = ray.get_runtime_context().runtime_env
    job_vars = job_env.get("env_vars") or {}
    ours = (job_env.get("worker_process_setup_hook") == wanted["worker_process_setup_hook"]
            and all(job_vars.get(name) == value for name, value in wanted["env_vars"].items()))
    task = ray.remote(num_cpus=CPUS_PER_TRIAL, max_retries=TASK_RETRIES, retry_exceptions=False,
                      runtime_env=None if ours else wanted)(sweep_cell)
    stopped = None
    try:
        pending = {task.remote(cell, sweep_id, store_path, index_url): cell for cell in cells}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                cell = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayTaskError as exc:  # the trial raised: a full disk stops the sweep, the rest is the cell's
                    cause = exc.cause
                    if isinstance(cause, StoreIOError):
                        stopped = stopped or str(cause)
                        for other in pending:
                            ray.cancel(other)
                    result = cell_result(cell, outcome=CRASHED, reason=f"{type(cause).__name__}: {cause}")
                except RayError as exc:  # the worker died twice, the node is gone, the task was cancelled
                    result = cell_result(cell, outcome=CRASHED, reason=f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
                finished(result)
    finally:
        if started_here:
            ray.shutdown()
    return stopped
