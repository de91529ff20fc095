"""Solve rates of the task experts and the reference planner, per task over seeds 0..N-1: prints JSON.

The grasp rule must not break a good plan: every task's expert script (``sufia.tasks.run.solve``)
and the scripted ``reference`` planner (a whole recorded trial, into a throwaway store) should
succeed on every seed. Failures are listed with their reasons.

    python bench/solve_rates.py                  # experts and reference planner, 10 seeds, weld mode
    python bench/solve_rates.py --seeds 3 --grasp friction --only expert
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from sufia.runner import TrialSpec, run_trial
from sufia.store.store import Store
from sufia.tasks.base import task_names
from sufia.tasks.run import solve


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--grasp", default="weld", help="grasp mode for the experts (the reference trials use the default)")
    parser.add_argument("--only", choices=("expert", "reference"), default=None)
    args = parser.parse_args(argv)
    if args.seeds < 1:
        print("error: --seeds must be >= 1", file=sys.stderr)
        return 2
    started = time.perf_counter()
    kinds = [args.only] if args.only else ["expert", "reference"]
    document: dict = {"seeds": args.seeds, "grasp": args.grasp, "solved": {}, "failures": []}
    with tempfile.TemporaryDirectory() as scratch:
        store = Store.open(Path(scratch) / "store", create=True)
        for kind in kinds:
            document["solved"][kind] = {}
            for task in task_names():
                solved = 0
                for seed in range(args.seeds):
                    if kind == "expert":
                        result = solve(task, seed, grasp=args.grasp)
                        ok, reason = bool(result["success"]), result["reason"]
                    else:
                        trial = run_trial(TrialSpec(task=task, seed=seed, model="reference"), store)
                        ok, reason = trial.outcome == "success", trial.reason
                    solved += ok
                    if not ok:
                        document["failures"].append({"kind": kind, "task": task, "seed": seed, "reason": reason})
                document["solved"][kind][task] = f"{solved}/{args.seeds}"
    document["all_solved"] = not document["failures"]
    document["wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(document, indent=1))
    return 0 if document["all_solved"] else 1


if __name__ == "__main__":
    sys.exit(main())
