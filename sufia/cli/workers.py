"""The one worker pool of the CLI: `trial run --workers` and `replay --where ... --workers`."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any


def run_in_processes(function: Callable[..., Any], jobs: Sequence[tuple], workers: int,
                     on_done: Callable[[tuple, Any, int], None] | None = None) -> list[Any]:
    """``function(*job)`` for every job in ``workers`` processes; the results in the order they finish.

    Processes are spawned, not forked: a child must not inherit the parent's MuJoCo and GL state or
    its open store. ``on_done(job, result, finished_so_far)`` runs in this process as each finishes."""
    results = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(function, *job): job for job in jobs}
        for finished, future in enumerate(as_completed(futures), start=1):
            results.append(future.result())
            if on_done is not None:
                on_done(futures[future], results[-1], finished)
    return results
