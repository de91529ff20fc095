"""Benchmark of sweeps at scale: prints JSON (one run; the machine is shared, so quote ratios).

    python bench/sweep.py [--quick] [--cells 8] [--rows 100000] [--skip-ray] [--skip-postgres]

1. Throughput: the same sweep (needle_lift, scripted reference, ``--cells`` seeds) run into a fresh
   store with the local executor at 1 and 2 workers and with Ray at 2 CPUs (Ray's start-up is timed
   apart; the target compares steady throughput). Trials per second = cells / wall time of run_sweep.
2. Queries at scale: an index filled with ``--rows`` synthetic trials (4 tasks × 5 models × 5
   variants × 2 perception modules, half of them replays of the other half under another model)
   through the real index code (Index.put_trials), on SQLite and on a PostgreSQL server started in a
   temporary directory (tests/postgres_server.py); then bench/reports_at_scale.py's query times (`trial ls`,
   Table I, --by model, --compare, the JSON document), each the median of 3 runs after a warm-up.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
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


def sweep_throughput(cells: int, skip_ray: bool) -> dict:
    from sufia.cli.workers import run_in_processes
    from sufia.sweep.execute import run_sweep
    from sufia.sweep.plan import plan_from_table

    plan = plan_from_table({"sweep": {"name": "bench", "tasks": ["needle_lift"], "seeds": list(range(cells))}}, Path("bench"))
    out: dict = {"cells": len(plan.cells)}
    runs = [("local_1", "local", 1), ("local_2", "local", 2)] + ([] if skip_ray else [("ray_2", "ray", 2)])
    for name, executor, workers in runs:
        with tempfile.TemporaryDirectory() as tmp:
            store = Store.open(Path(tmp) / "store", create=True)
            if executor == "ray":
                import ray

                start = time.perf_counter()
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
                out["ray_start_s"] = round(time.perf_counter() - start, 2)
            start = time.perf_counter()
            run = run_sweep(plan, store, executor=executor, workers=workers, pool=run_in_processes)
            wall = time.perf_counter() - start
            if executor == "ray":
                ray.shutdown()
            assert run.incomplete_cells() == 0, run.as_json()
            out[f"{name}_trials_per_s"] = round(len(plan.cells) / wall, 3)
            store.close()
    out["local_2_over_local_1"] = round(out["local_2_trials_per_s"] / out["local_1_trials_per_s"], 3)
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
    parser.add_argument("--cells", type=int, default=8)
    parser.add_argument("--rows", type=int, default=100_000)
    parser.add_argument("--skip-ray", action="store_true")
    parser.add_argument("--skip-postgres", action="store_true")
    parser.add_argument("--skip-sweep", action="store_true")
    args = parser.parse_args()
    cells, rows = (4, 20_000) if args.quick else (args.cells, args.rows)
    results: dict = {"note": "one run on a shared machine: compare ratios, not absolute times"}
    if not args.skip_sweep:
        results["sweep"] = sweep_throughput(cells, args.skip_ray)
    results["queries"] = {"rows": rows, "sqlite": query_times(rows, None)}
    if not args.skip_postgres:
        from postgres_server import PostgresServer

        with PostgresServer() as server:
            results["queries"]["postgresql"] = query_times(rows, server.new_database())
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
