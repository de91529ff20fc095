"""Simulation benchmark: prints JSON.

For every registered task scene: physics steps per second (arms holding still, recording off and
with a ListSink attached), the real-time factor that gives, and the expert solves' wall time
divided by simulated time, and the time to build a workspace (scene assembly, compilation,
renderer). For the endoscope: milliseconds per 512x512 RGB, depth and
segmentation frame. Medians over repeats, all measured in this one run.

    python bench/sim.py [--repeats 3] [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import mujoco

import sufia  # noqa: F401  (selects the EGL renderer)
from sufia.records import ListSink
from sufia.tasks.base import get_task, task_names

STEPS = 2000


def _steps_per_second(workspace, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        started = time.perf_counter()
        workspace.step(STEPS)
        rates.append(STEPS / (time.perf_counter() - started))
    return statistics.median(rates)


def _render_ms(workspace, repeats: int) -> dict[str, float]:
    camera = workspace.camera
    camera.update(workspace.data)
    camera.rgb()  # the first frame creates the GL context
    timings: dict[str, list[float]] = {"rgb": [], "depth": [], "segmentation": [], "full_frame": []}
    for _ in range(repeats * 5):
        for name, render in (("rgb", camera.rgb), ("depth", camera.depth), ("segmentation", camera.segmentation)):
            started = time.perf_counter()
            camera.update(workspace.data)
            render()
            timings[name].append((time.perf_counter() - started) * 1000)
        started = time.perf_counter()
        workspace.render()
        timings["full_frame"].append((time.perf_counter() - started) * 1000)
    return {name: round(statistics.median(values), 2) for name, values in timings.items()}


def bench_task(name: str, repeats: int, seeds: int) -> dict:
    task = get_task(name)
    result: dict = {}
    with task.build(task.sample_scenario(0)) as ws:
        timestep = ws.timestep
        result["timestep_s"] = timestep
        null_rate = _steps_per_second(ws, repeats)
        ws.sink = ListSink()
        list_rate = _steps_per_second(ws, repeats)
        result["steps_per_s"] = round(null_rate)
        result["real_time_factor"] = round(null_rate * timestep, 2)
        result["steps_per_s_listsink"] = round(list_rate)
        result["real_time_factor_listsink"] = round(list_rate * timestep, 2)
        result["render_ms"] = _render_ms(ws, repeats)
    ratios, successes, builds = [], 0, []
    for seed in range(seeds):
        scenario = task.sample_scenario(seed)
        started = time.perf_counter()
        workspace = task.build(scenario)  # scene assembly, compilation, renderer
        builds.append((time.perf_counter() - started) * 1000)
        with workspace as ws:
            ws.sink = ListSink()
            started = time.perf_counter()
            task.expert(ws)
            wall = time.perf_counter() - started
            successes += task.check(ws).success
            ratios.append(wall / ws.sim_time)
    result["expert_wall_over_sim_time"] = round(statistics.median(ratios), 4)
    result["expert_successes"] = f"{successes}/{seeds}"
    result["build_ms"] = round(statistics.median(builds), 1)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--tasks", nargs="*", default=None)
    args = parser.parse_args()
    report = {
        "benchmark": "sim",
        "mujoco": mujoco.__version__,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "tasks": {name: bench_task(name, args.repeats, args.seeds) for name in (args.tasks or task_names())},
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
