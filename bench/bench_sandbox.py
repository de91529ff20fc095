"""Cost of confining the LLM's code: worker start, one API round trip, and whole reference trials
in the confined worker against today's in-process sandbox, all measured in this one run.

Prints one JSON object (medians; ratios of medians measured here, interleaved so that the load of
a shared machine falls on both alike):
    python bench/bench_sandbox.py [--repeats 15] [--trials 5]
Targets: worker start <= 20 ms, API round trip <= 0.3 ms, reference trials within 5 %.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from sufia.planner.sandbox import check_code, run_code
from sufia.planner.sandbox_confine import seccomp_status
from sufia.planner.sandbox_process import CodeWorker, InProcessCode

TYPICAL_PLAN = """
import math
import numpy as np
grasp = [0.0311, 0.0018, 0.0009]
yaw = 1.983
lift_height = 0.03
open_gripper(0)
above = [grasp[0], grasp[1], grasp[2] + 0.01, yaw]
move_gripper(0, [above, [grasp[0], grasp[1], grasp[2], yaw]])
close_gripper(0)
path = [[grasp[0], grasp[1], z, yaw] for z in np.linspace(grasp[2], lift_height, 10)]
move_gripper(0, path)
expected = [0.0132, -0.0071, 0.0009 + lift_height - grasp[2]]
distance = math.dist(expected, [0.0133, -0.0070, 0.0299])
if verify_object("needle", expected):
    task_completed()
print(f"distance {distance:.4f}")
"""
CALLS = 2000
API_LOOP = f"for i in range({CALLS}):\n    move_gripper(0, [[0.01, 0.02, 0.03]])\n"


def _median_s(function, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        samples.append(time.perf_counter() - started)
    return statistics.median(samples)


def _api():
    return {name: (lambda *args, **kwargs: True) for name in (
        "open_gripper", "move_gripper", "close_gripper", "verify_object", "task_completed")}


def worker_start_ms(repeats: int, seccomp: bool) -> float:
    samples = []
    for _ in range(repeats):
        with CodeWorker(require_seccomp=seccomp) as worker:
            started = time.perf_counter()
            worker.run("x = 1", {})
            samples.append(time.perf_counter() - started)
    return statistics.median(samples) * 1e3


def reference_trials_s(trials: int) -> tuple[float, float]:
    """Median wall time of reference trials (needle lift, seeds 0..) in the worker and in-process."""
    import sufia.planner.loop as loop
    from sufia.runner import TrialSpec, run_trial
    from sufia.store.store import Store

    confined, in_process = [], []
    with tempfile.TemporaryDirectory() as folder:
        store = Store.open(Path(folder) / "store", create=True)
        run_trial(TrialSpec(task="needle_lift", seed=0), store)  # warm: the fork server, MuJoCo, caches
        for seed in range(trials):
            for runner, samples in ((CodeWorker, confined), (InProcessCode, in_process)):
                loop.CodeWorker = runner
                try:
                    started = time.perf_counter()
                    run_trial(TrialSpec(task="needle_lift", seed=seed), store)
                    samples.append(time.perf_counter() - started)
                finally:
                    loop.CodeWorker = CodeWorker
    return statistics.median(confined), statistics.median(in_process)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--trials", type=int, default=5)
    options = parser.parse_args()
    repeats = options.repeats
    seccomp, why = seccomp_status()
    api = _api()
    with CodeWorker(require_seccomp=seccomp) as worker:
        worker.run("x = 1", {})  # the fork server's warm-up is not a worker start
        plan_worker_s = _median_s(lambda: worker.run(TYPICAL_PLAN, api), repeats)
        api_loop_worker_s = _median_s(lambda: worker.run(API_LOOP, api), max(3, repeats // 3))
    start_ms = worker_start_ms(repeats, seccomp)
    api_loop_in_process_s = _median_s(lambda: run_code(API_LOOP, api), max(3, repeats // 3))
    plan_in_process_s = _median_s(lambda: run_code(TYPICAL_PLAN, api), repeats)
    check_s = _median_s(lambda: check_code(TYPICAL_PLAN), repeats)
    confined_s, in_process_s = reference_trials_s(options.trials)
    print(json.dumps({
        "benchmark": "sandbox",
        "seccomp": seccomp if seccomp else f"unavailable: {why}",
        "repeats": repeats,
        "worker_start_ms": round(start_ms, 2),
        "api_round_trip_ms": round((api_loop_worker_s - api_loop_in_process_s) / CALLS * 1e3, 4),
        "check_typical_plan_ms": round(check_s * 1e3, 3),
        "run_typical_plan_in_process_ms": round(plan_in_process_s * 1e3, 3),
        "run_typical_plan_worker_ms": round(plan_worker_s * 1e3, 3),
        "reference_trials": options.trials,
        "reference_trial_worker_s": round(confined_s, 3),
        "reference_trial_in_process_s": round(in_process_s, 3),
        "reference_trial_ratio": round(confined_s / in_process_s, 4),
    }, indent=2))


if __name__ == "__main__":
    main()
