"""The one worker pool of the CLI: `trial run --workers`, `replay --where ... --workers` and local sweeps.

Workers are forked from a multiprocessing fork server that has imported the trial's modules once
(WORKER_PRELOAD), so a worker starts with the simulator, the store, the planner and scipy loaded
instead of paying those imports again (~2-3 CPU-s a process), and with the first trial's one-time
work done (sufia/cli/fork_server_preload.py, ~0.5 CPU-s). The fork server itself never opens a
store, a GL context or a code sandbox, so a worker inherits none of them; each worker makes its own.
Where there is no fork server (not POSIX), workers are spawned as fresh interpreters.

Each worker gets its share of the CPUs for llvmpipe's rasterizer threads (LP_NUM_THREADS, one
per CPU by default), as Ray does for OpenMP's with OMP_NUM_THREADS, unless the environment sets
it: with 2 workers on 2 cores, 2 x 2 rasterizer threads no longer compete for them
(worker_preload.rasterizer_threads). The libraries that read OMP_NUM_THREADS are loaded in the
fork server, or run single-threaded (perception/onnx_model.py), and the code sandbox's server
sets its own.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing.context import BaseContext
from typing import Any

from sufia.worker_preload import RASTERIZER_THREADS_ENV, TRIAL_MODULES, rasterizer_threads

# Loaded once in the fork server: the trial's modules (sufia/worker_preload.py), then the fork
# server's own module, last: die with the driver; a first trial's one-time work.
WORKER_PRELOAD = (*TRIAL_MODULES, "sufia.cli.fork_server_preload")


def worker_context() -> BaseContext:
    """A fork server preloaded with WORKER_PRELOAD where the platform has one; else spawn."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(list(WORKER_PRELOAD))
        _ensure_fork_server()
        return context
    return multiprocessing.get_context("spawn")


def _ensure_fork_server() -> None:
    """Start the fork server, where it is not running, with PYTHONSAFEPATH=1: its ``-c`` would put the
    working directory first on its path, so a sufia checkout there (another tree's code) would be what
    it preloads and every worker runs, before fork_server_preload puts the driver's path back."""
    from multiprocessing import forkserver

    saved = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"
    try:
        forkserver.ensure_running()
    finally:
        if saved is None:
            del os.environ["PYTHONSAFEPATH"]
        else:
            os.environ["PYTHONSAFEPATH"] = saved


def start_pool_early() -> None:
    """Start the fork server now, without waiting: its preload (seconds) then runs while this process
    checks options and opens the store, instead of after. A no-op where workers are spawned."""
    worker_context()


def _cpus() -> int:
    """The CPUs this process may run on (its affinity mask, which containers narrow), else the machine's."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def worker_environment(workers: int, environment: Mapping[str, str] | None = None) -> dict[str, str]:
    """``environment`` (this process's by default) with each of ``workers`` processes' share of the CPUs
    for llvmpipe's rasterizer threads, where it does not set them itself."""
    env = dict(os.environ if environment is None else environment)
    share = max(1, _cpus() // max(1, workers))  # a worker per CPU or more: 1, its own thread
    env.setdefault(RASTERIZER_THREADS_ENV, rasterizer_threads(share))
    return env


def _start_worker(environment: dict[str, str], driver_pid: int) -> None:
    """In a worker, first: the environment of the process that made the pool now (worker_environment), not
    of the one that started the fork server (it may be older: the fork server lives as long as its parent),
    set before the worker makes its GL context, whose rasterizer threads it sizes; and, when
    forked, die with the fork server, which dies with the driver (fork_server_preload.py)."""
    os.environ.clear()
    os.environ.update(environment)
    if driver_pid == os.getppid() or not sys.platform.startswith("linux"):
        return  # spawned: the driver is the parent, whose death sufia.sweep.execute already handles
    from sufia.planner.sandbox_confine import die_with_parent

    die_with_parent()
    try:
        os.kill(driver_pid, 0)
    except ProcessLookupError:  # the driver (and so the fork server) died before the call above
        os._exit(1)


def run_in_processes(function: Callable[..., Any], jobs: Sequence[tuple], workers: int,
                     on_done: Callable[[tuple, Any, int], None] | None = None,
                     stop_on: type[BaseException] | tuple[type[BaseException], ...] = ()) -> list[Any]:
    """``function(*job)`` for every job in ``workers`` processes; the results in the order they finish.

    Processes are not forked from this one: a child must not inherit its MuJoCo and GL state or its
    open store (see the module docstring). ``on_done(job, result, finished_so_far)`` runs in this
    process as each finishes. At most ``workers`` jobs are in flight, so after a job raises one of
    ``stop_on`` (a full disk) no new job starts; those already running finish and are kept, then
    the first such error is raised."""
    results: list[Any] = []
    queue = list(jobs)
    running: dict[Future, tuple] = {}
    failure: BaseException | None = None
    with ProcessPoolExecutor(max_workers=workers, mp_context=worker_context(), initializer=_start_worker,
                             initargs=(worker_environment(workers), os.getpid())) as pool:
        while queue or running:
            while queue and failure is None and len(running) < workers:
                job = queue.pop(0)
                running[pool.submit(function, *job)] = job
            if not running:
                break
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                job = running.pop(future)
                try:
                    results.append(future.result())
                except stop_on as exc:
                    failure = failure or exc
                    continue
                if on_done is not None:
                    on_done(job, results[-1], len(results))
    if failure is not None:
        raise failure
    return results
