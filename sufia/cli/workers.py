"""The one worker pool of the CLI: `trial run --workers` and `replay --where ... --workers`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import Any


def run_in_processes(function: Callable[..., Any], jobs: Sequence[tuple], workers: int,
                     on_done: Callable[[tuple, Any, int], None] | None = None,
                     stop_on: type[BaseException] | tuple[type[BaseException], ...] = ()) -> list[Any]:
    """``function(*job)`` for every job in ``workers`` processes; the results in the order they finish.

    Processes are spawned, not forked: a child must not inherit the parent's MuJoCo and GL state or
    its open store. ``on_done(job, result, finished_so_far)`` runs in this process as each finishes.
    At most ``workers`` jobs are in flight, so after a job raises one of ``stop_on`` (a full disk) no
    new job starts; those already running finish and are kept, then the first such error is raised."""
    results: list[Any] = []
    queue = list(jobs)
    running: dict[Future, tuple] = {}
    failure: BaseException | None = None
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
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
