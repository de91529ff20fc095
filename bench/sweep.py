"""Benchmark of sweeps at scale: prints JSON (one run; the machine is shared, so quote ratios).

    python bench/sweep.py [--quick] [--cells 40] [--repeat 1] [--rows 100000] [--skip-ray] [--skip-spawn] [--skip-postgres] [--skip-queries]

1. Throughput: the same sweep (needle_lift, scripted reference, ``--cells`` seeds: 40 by default, the
   size of the paper's smallest grid, 4 tasks x 10 trials; each worker's start, ~0.35 CPU-s, weighs on a
   smaller sweep: 2 workers / 1 measured ~1.6 at 8 cells, ~1.8-1.9 at 12) run into a fresh
   store with the local executor at 1 worker (in this process), at 2 workers spawned as fresh
   interpreters (``local_2_spawn``, the pool before the fork server) and at 2 workers forked from the
   preloaded fork server (``local_2``, sufia/cli/workers.py), and with Ray at 2 CPUs. Start-up is
   timed apart: this process imports the trial's modules (one warm-up cell) before local_1, the
   fork server's preload is timed before local_2 (``pool_start_s``), and Ray's start with its
   workers warmed by their setup hook before ray_2 (``ray_start_s``); a spawned worker's imports
   stay inside local_2_spawn. Trials per second = cells / wall time of run_sweep;
   per CPU-second counts this process and every worker; ``*_split`` shows the trials' own wall time
   against the rest, and where the cores went: each cell's CPU in the process that ran it and in its
   code sandbox (median of the cells after a process's first), the extra of a worker's first cell
   (its GL context, first frames and code sandbox start, paid inside the run), the driver's CPU, and
   the core-seconds no cell used (another process held the core, the pool's start, an idle end).
   ``timeline`` says when: per worker, the wait for its first cell, the gaps between cells and the
   end after its last (another worker's tail, then the pool's shutdown), from each cell's start and
   end, and how long its threads waited for a core in its cells (schedstat's run delay: another
   process held it). The load average before and after is printed, and ``others_core_s``, the
   core-seconds that other processes of the machine used during the run (/proc/stat less ours): at
   a load above 1 on 2 cores the ratio says little. ``--repeat N`` runs local_1 and local_2 N times
   in turn and lists each pair's ratio; ``--skip-spawn`` leaves local_2_spawn out.
2. Queries at scale: an index filled with ``--rows`` synthetic trials (4 tasks × 5 models × 5
   variants × 2 perception modules, half of them replays of the other half under another model)
   through the real index code (Index.put_trials), on SQLite and on a PostgreSQL server started in a
   temporary directory (tests/postgres_server.py); then bench/reports_at_scale.py's query times (`trial ls`,
   Table I, --by model, --compare, the JSON document), each the median of 3 runs after a warm-up.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import itertools
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "egl")

from sufia.store.store import Store
from sufia.store.summary import TrialSummary

TASKS = ("needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion")
MODELS = ("gpt-4", "gpt-4-turbo", "mixtral", "llama-3", "claude")
OUTCOMES = (("success", None, "checker passed"), ("failure", "planning", "wrong target"),
            ("failure", "execution", "needle dropped"), ("transferred", None, "handed back"))


def _process_cpu_s(pid: int, children: bool = False) -> float:
    """CPU seconds so far of a live process, or of its children that it has reaped."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    first = 13 if children else 11  # utime, stime; then cutime, cstime
    return (int(fields[first]) + int(fields[first + 1])) / os.sysconf("SC_CLK_TCK")


def _fork_server_pid() -> int | None:
    from multiprocessing import forkserver

    return forkserver._forkserver._forkserver_pid  # type: ignore[attr-defined]


def _cpu_s() -> float:
    """CPU seconds of this process and of every worker that has ended: spawned ones are this process's
    children; forked ones are the fork server's, which reaps them (it is reaped only when we exit)."""
    me, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    total = me.ru_utime + me.ru_stime + children.ru_utime + children.ru_stime
    pid = _fork_server_pid()
    return total + (_process_cpu_s(pid, children=True) if pid else 0.0)


def start_worker_pool() -> dict:
    """Start the local pool's fork server (it imports the trial's modules once) and time that apart,
    as Ray's start-up is: the throughput below is then the sweep's, not the interpreter's."""
    from multiprocessing import forkserver

    from sufia.cli.workers import worker_context

    if worker_context().get_start_method() != "forkserver":
        return {"pool_start": "spawn (no fork server on this platform)"}
    start = time.perf_counter()
    forkserver.ensure_running()
    # The fork server answers once its preload is done: a no-op process started through it waits for that.
    probe = worker_context().Process(target=int)
    probe.start()
    probe.join()
    wall = time.perf_counter() - start
    pid = _fork_server_pid()
    assert pid is not None
    return {"pool_start_s": round(wall, 2), "fork_server_preload_cpu_s": round(_process_cpu_s(pid), 2)}


def _hold_cpu(seconds: float) -> None:
    time.sleep(seconds)


def start_ray(workers: int) -> dict:
    """Start a local Ray instance with the sweep's job environment and wait until ``workers`` of its
    workers are warm (their setup hook has imported the trial's modules): timed apart, as the local
    pool's fork server is, so that the throughput below is the sweep's."""
    import ray

    from sufia.sweep.ray_executor import CPUS_PER_TRIAL, job_runtime_env

    start = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, runtime_env=job_runtime_env())
    init_s = time.perf_counter() - start
    # As many concurrent tasks as workers, each holding its CPU a moment, land on distinct workers.
    hold = ray.remote(num_cpus=CPUS_PER_TRIAL)(_hold_cpu)
    ray.get([hold.remote(0.2) for _ in range(workers)])
    return {"ray_init_s": round(init_s, 2), "ray_start_s": round(time.perf_counter() - start, 2)}


def measured_cell(run_cell, *args) -> dict:
    """``run_cell(*args)`` (sufia.sweep.execute's), with the CPU it took in the process that ran it (all its threads: llvmpipe's too) and in
    that process's code sandbox (its server, started by a process's first trial or, in a pool worker,
    cloned from the pool's template, and the code workers it forked and reaped): what the sweep's
    processes spent on this cell, wherever it ran."""
    from sufia.planner import sandbox_server

    def sandbox_cpu() -> float:
        server = sandbox_server._server
        if server is None:
            return 0.0
        pid = server.process.pid if server.process is not None else server.pid  # a clone has no process handle
        return _process_cpu_s(pid) + _process_cpu_s(pid, children=True)

    cpu, sandbox, waited = time.process_time(), sandbox_cpu(), _waited_for_a_core_s()
    start = time.monotonic()  # CLOCK_MONOTONIC: one clock for every process of the machine
    result = run_cell(*args)
    result["_cpu"] = {"pid": os.getpid(), "process_s": time.process_time() - cpu, "sandbox_s": sandbox_cpu() - sandbox,
                      "start": start, "end": time.monotonic(), "waited_s": _waited_for_a_core_s() - waited}
    return result


def _waited_for_a_core_s() -> float:
    """Seconds this process's live threads have been runnable but waiting for a core (the run_delay of
    /proc/PID/task/*/schedstat; 0 where the kernel keeps none): on a quiet machine, ~0 with a worker per core."""
    total = 0
    for stat in Path("/proc/self/task").glob("*/schedstat"):
        try:
            total += int(stat.read_text().split()[1])
        except (OSError, IndexError, ValueError):  # a thread that ended meanwhile
            continue
    return total / 1e9


def _machine_busy_core_s() -> float:
    """Core-seconds every process of the machine has used since boot (/proc/stat: all but idle and iowait)."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:8]]
    user, nice, system, _idle, _iowait, irq, softirq = fields
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


def timeline(cells: list[dict], run_start: float, run_end: float) -> dict:
    """When each worker ran cells in the run (``cells``: measured_cell's ``_cpu`` entries): per worker, the
    wait before its first cell (the pool's start), the gaps between cells (handing out the next), the time
    from its last cell's end to the run's (another worker's tail, then the pool's shutdown), its time in
    cells and how much of that its threads waited for a core (held by another process); and the spread
    of the cells' wall times."""
    by_worker: dict[int, list[dict]] = {}
    for cell in cells:
        by_worker.setdefault(cell["pid"], []).append(cell)
    workers = []
    for runs in by_worker.values():
        runs.sort(key=lambda c: c["start"])
        gaps = sum(b["start"] - a["end"] for a, b in itertools.pairwise(runs))
        workers.append({"cells": len(runs), "first_start_s": round(runs[0]["start"] - run_start, 2),
                        "gaps_s": round(gaps, 2), "idle_end_s": round(run_end - runs[-1]["end"], 2),
                        "busy_s": round(sum(c["end"] - c["start"] for c in runs), 2),
                        "waited_for_a_core_s": round(sum(c["waited_s"] for c in runs), 2)})
    walls = sorted(c["end"] - c["start"] for c in cells)
    return {"workers": workers, "cell_wall_s": {"min": round(walls[0], 2), "median": round(statistics.median(walls), 2),
                                                "max": round(walls[-1], 2)}}


def cpu_split(results: list[dict], workers: int, wall: float, driver_cpu: float | None, warm: bool) -> dict:
    """Where the cores went, from each cell's CPU (measured_cell): a cell's CPU after its process's first
    (median), the extra of a process's first cell (per worker: its GL context and first frames, its code
    sandbox's start), and the core-seconds the run had (workers x wall) that no cell of ours used: waiting
    for a core held by another process (the machine's load), the pool's start, and a worker idle at the end."""
    seen: set[int] = set()
    first, later = [], []
    for result in results:
        cpu = result["_cpu"]
        total = cpu["process_s"] + cpu["sandbox_s"]
        (later if warm or cpu["pid"] in seen else first).append(total)
        seen.add(cpu["pid"])
    steady = statistics.median(later) if later else statistics.median(first)
    cells_cpu = sum(first) + sum(later)
    extra = round(sum(first) / len(first) - steady, 3) if first else None
    return {"cell_cpu_s_median": round(steady, 3), "first_cell_extra_cpu_s_per_worker": extra,
            "cells_cpu_s": round(cells_cpu, 2), "driver_cpu_s": None if driver_cpu is None else round(driver_cpu, 2),
            "core_s_not_in_cells": round(workers * wall - cells_cpu - (driver_cpu or 0.0), 2)}


def sweep_throughput(cells: int, skip_ray: bool, repeat: int = 1, skip_spawn: bool = False) -> dict:
    """Trials per second and per CPU-second of the same sweep at 1 and 2 local workers (and Ray),
    with the split: the trials' own wall time (from their summaries) and what the run spent besides
    (worker start-up: GL context, code sandbox, scene compile, and waiting for a core), and each
    cell's CPU (measured_cell). ``repeat``: local_1 and local_2 run again, one after the other, that
    many times in all; the ratio of each pair is listed, and the first pair's figures are the ones shown."""
    from multiprocessing import get_context

    import sufia.cli.workers as workers_module
    import sufia.sweep.execute as execute_module
    from sufia.cli.workers import run_in_processes
    from sufia.sweep.execute import run_cell, run_sweep
    from sufia.sweep.plan import plan_from_table

    plan = plan_from_table({"sweep": {"name": "bench", "tasks": ["needle_lift"], "seeds": list(range(cells))}}, Path("bench"))
    out: dict = {"cells": len(plan.cells), "load_average_before": [round(x, 2) for x in os.getloadavg()]}
    preloaded = workers_module.worker_context
    # Import the trial's modules in this process first (timed apart), so local_1 measures trials, as
    # local_2 does after start_worker_pool: start-up is reported, not mixed into the ratio.
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        warm = plan_from_table({"sweep": {"name": "warm", "tasks": ["needle_lift"], "seeds": [999]}}, Path("bench"))
        Store.open(Path(tmp) / "store", create=True).close()
        run_cell(warm.cells[0], warm.id, str(Path(tmp) / "store"), None)
    out["in_process_warm_up_s"] = round(time.perf_counter() - start, 2)
    runs = [("local_1", "local", 1)] + ([] if skip_spawn else [("local_2_spawn", "local", 2)]) + [("local_2", "local", 2)]
    runs += [] if skip_ray else [("ray_2", "ray", 2)]
    runs += [(f"{name}_again{i}", "local", w) for i in range(1, repeat) for name, w in (("local_1", 1), ("local_2", 2))]
    # Every local run's cells go through measured_cell: in this process (local_1: run_sweep calls run_cell
    # itself) as in the workers (the pool is handed it).
    def measured_pool(_function, jobs, *args, **kwargs):
        return run_in_processes(functools.partial(measured_cell, run_cell), jobs, *args, **kwargs)

    for name, executor, workers in runs:
        # local_2_spawn: the pool as it was, every worker a fresh interpreter importing everything itself.
        workers_module.worker_context = (lambda: get_context("spawn")) if name == "local_2_spawn" else preloaded
        with tempfile.TemporaryDirectory() as tmp:
            store = Store.open(Path(tmp) / "store", create=True)
            if executor == "ray":
                import ray

                out.update(start_ray(workers))
            elif name == "local_2":
                out.update(start_worker_pool())
            execute_module.run_cell = functools.partial(measured_cell, run_cell) if workers == 1 else run_cell
            cpu_before, driver_before, machine_before = _cpu_s(), time.process_time(), _machine_busy_core_s()
            start, run_start = time.perf_counter(), time.monotonic()
            run = run_sweep(plan, store, executor=executor, workers=workers, pool=measured_pool)
            wall, run_end = time.perf_counter() - start, time.monotonic()
            cpu, driver_cpu = _cpu_s() - cpu_before, time.process_time() - driver_before
            machine_busy = _machine_busy_core_s() - machine_before
            execute_module.run_cell = run_cell
            if executor == "ray":
                ray.shutdown()
            assert run.incomplete_cells() == 0, run.as_json()
            trial_wall = sum(r["wall_time_s"] for r in run.results)
            out[f"{name}_trials_per_s"] = round(len(plan.cells) / wall, 3)
            out[f"{name}_split"] = {
                "wall_s": round(wall, 2), "cpu_s": round(cpu, 2) if executor == "local" else None,
                "trials_wall_s": round(trial_wall, 2),
                # Wall time not inside a trial, per worker: start-up, the pool, and idle ends.
                "outside_trials_per_worker_s": round(wall - trial_wall / workers, 2),
            }
            if executor == "local":
                out[f"{name}_trials_per_cpu_s"] = round(len(plan.cells) / cpu, 3)
                # In local_1 this process ran the cells: its CPU is theirs, not a driver's.
                out[f"{name}_split"].update(cpu_split(run.results, workers, wall, None if workers == 1 else driver_cpu,
                                                      warm=workers == 1))
                cells = [r.pop("_cpu") for r in run.results]
                out[f"{name}_split"]["timeline"] = timeline(cells, run_start, run_end)
                # The machine's busy core-seconds in the run besides this sweep's (other users of the machine):
                # ours are this process's, its workers' and their code sandboxes' (servers, not reaped, are not in cpu).
                ours = cpu + sum(c["sandbox_s"] for c in cells)
                out[f"{name}_split"]["machine_busy_core_s"] = round(machine_busy, 2)
                out[f"{name}_split"]["others_core_s"] = round(machine_busy - ours, 2)
            store.close()
    workers_module.worker_context = preloaded
    out["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    out["local_2_over_local_1"] = round(out["local_2_trials_per_s"] / out["local_1_trials_per_s"], 3)
    if repeat > 1:
        pairs = [("", "")] + [(f"_again{i}", f"_again{i}") for i in range(1, repeat)]
        ratios = [out[f"local_2{b}_trials_per_s"] / out[f"local_1{a}_trials_per_s"] for a, b in pairs]
        out["local_2_over_local_1_runs"] = [round(r, 3) for r in ratios]
        out["local_2_over_local_1_median"] = round(statistics.median(ratios), 3)
    if not skip_spawn:
        out["local_2_spawn_over_local_1"] = round(out["local_2_spawn_trials_per_s"] / out["local_1_trials_per_s"], 3)
    if not skip_ray:
        out["ray_2_over_local_2"] = round(out["ray_2_trials_per_s"] / out["local_2_trials_per_s"], 3)
    return out


def synthetic_trials(rows: int):
    """(summary, extra) pairs: originals of gpt-4 and their replays under mixtral, with every other column varied."""
    prompt = hashlib.sha256(b"prompt").hexdigest()
    scene = hashlib.sha256(b"scene").hexdigest()
    for i in range(rows):
        original = i % 2 == 0
        base = i - (0 if original else 1)
        outcome, mode, reason = OUTCOMES[(i * 7 + (0 if original else 3)) % len(OUTCOMES)]
        model = MODELS[(base // 2) % len(MODELS)] if original else "mixtral"
        if original and model == "mixtral":
            model = "gpt-4"
        summary = TrialSummary(
            id=f"t{i:07d}", task=TASKS[(base // 2) % len(TASKS)], seed=base // 2, variant=f"N{(base // 2) % 5 + 1}",
            model=model, provider="openai", model_id=model, perception=("sim-segmentation", "color")[(base // 10) % 2],
            prompt_sha256=prompt, scene_sha256=scene, success=outcome == "success", outcome=outcome, failure_mode=mode,
            reason=reason, planning_steps=6 + i % 3, llm_calls=1 + i % 2, prompt_tokens=900, completion_tokens=80,
            llm_latency_s=0.7, sim_time_s=12.0, wall_time_s=3.0, started_at=f"2026-12-01T{i // 36000 % 24:02d}:{i // 600 % 60:02d}:{i // 10 % 60:02d}.{i % 10}Z",
            host="bench", operator="bench", file=f"trials/t{i:07d}.mcap", parent_id=None if original else f"t{base:07d}",
            changes={} if original else {"model": "mixtral"}, versions={"sufia": "0.1.0"})
        yield summary, {"extra": {"template_name": "needle_lift.md", "instruction": "Lift the needle.", "header": {},
                                  "checker": {}}}


def query_times(rows: int, index_url: str | None) -> dict:
    """The 100k-trial query times: bench/reports_at_scale.py's (trial ls, Table I, --by model, --compare, JSON)."""
    from reports_at_scale import query_times as report_query_times

    return report_query_times(rows, index_url, repeat=3)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="4 cells and 20,000 rows")
    parser.add_argument("--cells", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=1, help="run local_1 and local_2 this many times, in turn")
    parser.add_argument("--rows", type=int, default=100_000)
    parser.add_argument("--skip-ray", action="store_true")
    parser.add_argument("--skip-spawn", action="store_true", help="leave out local_2_spawn (the pool without its fork server)")
    parser.add_argument("--skip-postgres", action="store_true")
    parser.add_argument("--skip-sweep", action="store_true")
    parser.add_argument("--skip-queries", action="store_true")
    args = parser.parse_args()
    cells, rows = (4, 20_000) if args.quick else (args.cells, args.rows)
    results: dict = {"note": "one run on a shared machine: compare ratios, not absolute times"}
    if not args.skip_sweep:
        results["sweep"] = sweep_throughput(cells, args.skip_ray, args.repeat, args.skip_spawn)
    if args.skip_queries:
        print(json.dumps(results, indent=2))
        return
    results["queries"] = {"rows": rows, "sqlite": query_times(rows, None)}
    if not args.skip_postgres:
        from postgres_server import PostgresServer

        with PostgresServer() as server:
            results["queries"]["postgresql"] = query_times(rows, server.new_database())
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
