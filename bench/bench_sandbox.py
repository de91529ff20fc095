"""Sandbox cost: static check, a typical plan, and the per-step overhead of the budget hooks.

Prints one JSON object (medians over the repeats; ratios measured in this run):
    python bench/bench_sandbox.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from sufia.planner.sandbox import check_code, run_code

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

LOOP = "total = 0\nfor i in range(200000):\n    total += i * i\n"


def _median_s(function, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        samples.append(time.perf_counter() - started)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=15)
    repeats = parser.parse_args().repeats
    api = {name: (lambda *args, **kwargs: True) for name in (
        "open_gripper", "move_gripper", "close_gripper", "verify_object", "task_completed")}

    check_s = _median_s(lambda: check_code(TYPICAL_PLAN), repeats)
    plan_s = _median_s(lambda: run_code(TYPICAL_PLAN, api), repeats)
    compiled = compile(LOOP, "<plain>", "exec")
    plain_loop_s = _median_s(lambda: exec(compiled, {}), repeats)
    sandbox_loop_s = _median_s(lambda: run_code(LOOP, {}), repeats)
    steps = run_code(LOOP, {}).steps
    print(json.dumps({
        "benchmark": "sandbox",
        "repeats": repeats,
        "check_typical_plan_ms": round(check_s * 1e3, 3),
        "run_typical_plan_ms": round(plan_s * 1e3, 3),
        "loop_200k_plain_ms": round(plain_loop_s * 1e3, 2),
        "loop_200k_sandbox_ms": round(sandbox_loop_s * 1e3, 2),
        "loop_slowdown_ratio": round(sandbox_loop_s / plain_loop_s, 2),
        "overhead_per_step_ns": round((sandbox_loop_s - plain_loop_s) / steps * 1e9, 1),
    }, indent=2))


if __name__ == "__main__":
    main()
