"""Running a sweep's plan: skip the cells recorded complete, run the rest on an executor, collect results.

A cell is *complete* when the index holds a trial of it (sweep_id + cell_key, from the trial's
header) that finished with a result about the model: status complete/repaired and outcome success,
failure or transferred. A trial ended by the infrastructure (outcome error), interrupted, or cut
short with its worker (incomplete file) does not complete its cell, so a re-run runs the cell again.
Recording is idempotent per cell: a worker about to run a cell that another attempt already
completed (a retried Ray task whose first attempt got as far as recording) returns that trial.

Executors: ``local`` runs trials in this process (one worker) or in spawned processes
(sufia/cli/workers.run_in_processes); ``ray`` runs each as a Ray task (sufia/sweep/ray_executor.py).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sufia.store.errors import StoreIOError
from sufia.sweep.plan import Cell, SweepPlan

if TYPE_CHECKING:
    from sufia.store.store import Store

COMPLETE_OUTCOMES = ("success", "failure", "transferred")
COMPLETE_STATUSES = ("complete", "repaired")
CRASHED = "crashed"
"""Outcome of a cell whose trial raised or whose worker died: nothing about the model was measured."""


def complete_cells(index, sweep_id: str) -> dict[str, str]:
    """Cell key -> id of the (first) trial that completed it."""
    done: dict[str, str] = {}
    for row in index.sweep_cells(sweep_id):
        if row["cell_key"] and row["status"] in COMPLETE_STATUSES and row["outcome"] in COMPLETE_OUTCOMES:
            done.setdefault(row["cell_key"], row["id"])
    return done


NOT_RUN = "not run"


def sweep_status(plan: SweepPlan, index) -> dict[str, Any]:
    """Where each planned cell stands, from the index alone (nothing is run): ``complete`` with the
    trial that completed it, else the outcome of its latest attempt (error, interrupted, an
    incomplete file's status), else ``not run``. ``index`` None: a store that does not exist yet."""
    attempts: dict[str, list[dict[str, Any]]] = {}
    for row in index.sweep_cells(plan.id) if index is not None else []:
        attempts.setdefault(row["cell_key"], []).append(row)
    cells: list[dict[str, Any]] = []
    counts: dict[str, int] = {}
    for cell in plan.cells:
        rows = attempts.get(cell.key, [])
        done = next((r for r in rows if r["status"] in COMPLETE_STATUSES and r["outcome"] in COMPLETE_OUTCOMES), None)
        latest = done or (rows[-1] if rows else None)
        state: str
        if done is not None:
            state = "complete"
        elif latest is None:
            state = NOT_RUN
        else:
            state = latest["outcome"] if latest["status"] in COMPLETE_STATUSES and latest["outcome"] else latest["status"]
        counts[state] = counts.get(state, 0) + 1
        cells.append({"cell": cell.key, "task": cell.task, "variant": cell.variant, "seed": cell.seed, "model": cell.model,
                      "perception": cell.perception, "repeat": cell.repeat, "state": state,
                      "outcome": latest["outcome"] if latest else None, "trial_id": latest["id"] if latest else None,
                      "attempts": len(rows)})
    return {"sweep": {"id": plan.id, "name": plan.name}, "count": len(plan.cells), "complete": counts.get("complete", 0),
            "states": counts, "cells": cells}


def cell_result(cell: Cell, summary: Any = None, *, trial: dict[str, Any] | None = None, outcome: str | None = None,
                reason: str | None = None, already: bool = False) -> dict[str, Any]:
    """One line of the sweep's results: the cell and what its trial came to."""
    if summary is not None:
        data = summary.model_dump()
        trial = {k: data[k] for k in ("id", "outcome", "success", "failure_mode", "wall_time_s", "reason")}
    out: dict[str, Any] = {"cell": cell.key, "task": cell.task, "variant": cell.variant, "seed": cell.seed,
                           "model": cell.model, "perception": cell.perception, "repeat": cell.repeat}
    if cell.replay_of is not None:
        out["replay_of"] = cell.replay_of
    if trial is not None:
        out.update(trial_id=trial["id"], outcome=trial["outcome"], success=trial["success"],
                   failure_mode=trial["failure_mode"], wall_time_s=trial["wall_time_s"])
        if trial["outcome"] not in COMPLETE_OUTCOMES:
            out["reason"] = trial.get("reason", "")
    else:
        out.update(trial_id=None, outcome=outcome or CRASHED, success=None, failure_mode=None, wall_time_s=None,
                   reason=reason or "")
    if already:
        out["already_recorded"] = True
    return out


def _die_with_parent() -> None:
    """In a local worker process: be killed when the driver dies (Linux PR_SET_PDEATHSIG). A driver
    SIGKILLed alone would otherwise leave its workers finishing their trials while a resumed sweep
    runs the same cells again."""
    import multiprocessing

    if multiprocessing.parent_process() is None or not sys.platform.startswith("linux"):
        return  # the driver's own process, or a Ray worker (Ray retries what its dead driver left)
    from sufia.planner.sandbox_confine import die_with_parent

    die_with_parent()
    parent = multiprocessing.parent_process()
    if parent is not None and not parent.is_alive():  # the driver died before the call above
        os._exit(1)


_pool_worker_store: tuple[tuple[str, str | None], Store] | None = None
"""(store path, index URL) and the store a local pool worker keeps open for its next cells."""


def _cell_store(store_path: str, index_url: str | None) -> tuple[Store, bool]:
    """The store a cell records into, and whether it is kept open after the cell.

    A local pool worker (a child of this sweep's driver, living as long as its pool) opens it once:
    opening checks the index's tables in a write transaction, and with two workers starting cells at
    once those transactions queued on each other's lock (SQLite's busy handler sleeps 1, 2, 5 ms...).
    The driver's own cells and a Ray worker (which outlives a sweep; the index may be rebuilt
    meanwhile) open it per cell."""
    import multiprocessing

    from sufia.store.store import Store

    global _pool_worker_store
    if multiprocessing.parent_process() is None:
        return Store.open(Path(store_path), create=True, index_url=index_url), False
    key = (store_path, index_url)
    if _pool_worker_store is None or _pool_worker_store[0] != key:
        if _pool_worker_store is not None:
            _pool_worker_store[1].close()
            _pool_worker_store = None
        _pool_worker_store = (key, Store.open(Path(store_path), create=True, index_url=index_url))
    return _pool_worker_store[1], True


def _forget_pool_worker_store() -> None:
    """Close a pool worker's kept store (after the disk or the index failed: the next cell opens it anew)."""
    global _pool_worker_store
    if _pool_worker_store is not None:
        kept, _pool_worker_store = _pool_worker_store[1], None
        kept.close()


def run_cell(cell: Cell, sweep_id: str, store_path: str, index_url: str | None) -> dict[str, Any]:
    """Run one cell into the store and return its result; runs in a worker (process or Ray task).

    A StoreIOError (the disk or the index failed) is raised: the driver stops starting cells. Any
    other failure of the trial comes back as outcome 'crashed' with its reason."""
    _die_with_parent()

    store, kept = _cell_store(store_path, index_url)
    try:
        done = complete_cells(store.index, sweep_id).get(cell.key)
        if done is not None:  # another attempt at this cell got as far as recording it
            return cell_result(cell, store.get(done), already=True)
        from sufia.runner import run_trial

        try:
            if cell.replay_of is not None:
                from sufia.replay.runner import replay_trial

                report = replay_trial(store, cell.replay_of, model=cell.model, perception=cell.perception,
                                      prompt_path=Path(cell.prompt) if cell.prompt else None,
                                      sweep={"id": sweep_id, "cell": cell.key})
                assert report.replay_id is not None
                summary = store.get(report.replay_id)
            else:
                summary = run_trial(cell.spec(sweep_id), store)
        except StoreIOError:
            raise
        except Exception as exc:  # noqa: BLE001 - one cell's failure is reported, the sweep goes on
            return cell_result(cell, outcome=CRASHED, reason=f"{type(exc).__name__}: {exc}")
        return cell_result(cell, summary)
    except BaseException:  # the disk or the index failed, or the worker is interrupted: open it anew next time
        if kept:
            _forget_pool_worker_store()
        raise
    finally:
        if not kept:
            store.close()


@dataclass
class SweepRun:
    plan: SweepPlan
    skipped: list[dict[str, Any]] = field(default_factory=list)
    """Cells already complete before this run (their recorded trials)."""
    results: list[dict[str, Any]] = field(default_factory=list)
    """Cells run now, in the order they finished."""
    stopped: str | None = None
    """Why the run stopped before every cell was tried (a full disk, a broken worker pool)."""

    def outcomes(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for result in self.results:
            counts[result["outcome"]] = counts.get(result["outcome"], 0) + 1
        return counts

    def incomplete_cells(self) -> int:
        """Planned cells that still have no complete trial."""
        complete = {r["cell"] for r in self.skipped + self.results if r["outcome"] in COMPLETE_OUTCOMES}
        return sum(1 for c in self.plan.cells if c.key not in complete)

    def as_json(self) -> dict[str, Any]:
        return {"sweep": {"id": self.plan.id, "name": self.plan.name}, "count": len(self.plan.cells),
                "skipped": len(self.skipped), "ran": len(self.results), "outcomes": self.outcomes(),
                "incomplete_cells": self.incomplete_cells(), "stopped": self.stopped,
                "results": sorted(self.skipped + self.results, key=lambda r: r["cell"])}


def record_sweep(store, plan: SweepPlan) -> None:
    from sufia.store.provenance import utc_now_iso

    store.require_writable("run a sweep")
    store.index.put_sweep(plan.id, plan.name, len(plan.cells), plan.normalized, utc_now_iso())


def run_sweep(plan: SweepPlan, store, *, executor: str = "local", workers: int = 1, ray_address: str | None = None,
              pool: Callable[..., list[Any]] | None = None,
              on_start: Callable[[int, int], None] | None = None,
              on_result: Callable[[dict[str, Any]], None] | None = None) -> SweepRun:
    """Run the cells of ``plan`` not yet complete in ``store``. ``on_start(to_run, skipped)`` is called
    once before the first cell, ``on_result(result)`` as each cell finishes (in this process).

    ``pool``: the local executor's worker pool for ``workers`` > 1, with the signature of
    sufia.cli.workers.run_in_processes (the CLI's one pool, passed in so this library stays below the CLI)."""
    record_sweep(store, plan)
    done = complete_cells(store.index, plan.id)
    run = SweepRun(plan)
    todo = []
    for cell in plan.cells:
        if cell.key in done:
            run.skipped.append(cell_result(cell, store.get(done[cell.key]), already=True))
        else:
            todo.append(cell)
    if on_start is not None:
        on_start(len(todo), len(run.skipped))

    def finished(result: dict[str, Any]) -> None:
        run.results.append(result)
        if on_result is not None:
            on_result(result)

    store_path, index_url = str(store.path), store.index_url
    if executor == "ray":
        from sufia.sweep.ray_executor import run_on_ray

        run.stopped = run_on_ray(todo, plan.id, store_path, index_url, finished, address=ray_address, num_cpus=workers)
    elif workers == 1 or len(todo) <= 1 or pool is None:
        try:
            for cell in todo:
                finished(run_cell(cell, plan.id, store_path, index_url))
                if run.results[-1]["outcome"] == "interrupted":  # Ctrl-C inside the trial: stop the sweep
                    run.stopped = "interrupted"
                    break
        except StoreIOError as exc:
            run.stopped = str(exc)
    else:
        from concurrent.futures.process import BrokenProcessPool

        def on_done(_job: tuple, result: dict[str, Any], _count: int) -> None:
            finished(result)

        try:
            pool(run_cell, [(c, plan.id, store_path, index_url) for c in todo], workers, on_done, stop_on=StoreIOError)
        except BrokenProcessPool:  # a worker died (killed, out of memory): the cells not finished stay to run
            run.stopped = "a worker process died; run the sweep again to run the cells left"
        except StoreIOError as exc:
            run.stopped = str(exc)
    return run
