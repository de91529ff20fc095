"""Benchmark of the vessel_dilation and shunt_insertion scenes; prints one JSON document.

For each scene: physics steps per second through Workspace.step (arm holding still, with a
ListSink attached so record emission is counted), the real-time factor that implies, milliseconds
per 512x512 RGB, depth and segmentation frame from the endoscope, and the expert's wall time
divided by its simulated time (median over seeds). Medians of repeated runs, measured in one run.

    python bench/sim_tasks2.py [--repeats 5] [--steps 2000] [--seeds 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import sufia  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)
import mujoco

from sufia.store.records import ListSink
from sufia.tasks.base import get_task

TASKS = ("vessel_dilation", "shunt_insertion")


def steps_per_second(task, steps: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        ws = task.build(task.sample_scenario(0))
        ws.sink = ListSink()
        try:
            start = time.perf_counter()
            ws.step(steps)
            rates.append(steps / (time.perf_counter() - start))
        finally:
            ws.close()
    return statistics.median(rates)


def frame_ms(task, repeats: int) -> dict[str, float]:
    ws = task.build(task.sample_scenario(0))
    try:
        camera = ws.camera
        renderer = camera.renderer
        times = {"rgb_ms": [], "depth_ms": [], "segmentation_ms": []}
        modes = {
            "rgb_ms": (lambda: None, lambda: None),
            "depth_ms": (renderer.enable_depth_rendering, renderer.disable_depth_rendering),
            "segmentation_ms": (renderer.enable_segmentation_rendering, renderer.disable_segmentation_rendering),
        }
        for _ in range(repeats + 1):  # the first round warms the GL context up
            for key, (enable, disable) in modes.items():
                enable()
                start = time.perf_counter()
                renderer.update_scene(ws.data, camera=camera.camera_id)
                renderer.render()
                times[key].append((time.perf_counter() - start) * 1e3)
                disable()
        return {key: round(statistics.median(values[1:]), 2) for key, values in times.items()}
    finally:
        ws.close()


def expert_ratio(task, seeds: int) -> dict[str, float]:
    ratios, successes = [], 0
    for seed in range(seeds):
        ws = task.build(task.sample_scenario(seed))
        try:
            start = time.perf_counter()
            task.expert(ws)
            wall = time.perf_counter() - start
            ratios.append(wall / ws.sim_time)
            successes += task.check(ws).success
        finally:
            ws.close()
    return {"expert_wall_over_sim": round(statistics.median(ratios), 4), "expert_successes": successes, "expert_seeds": seeds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    scenes = {}
    for name in TASKS:
        task = get_task(name)
        rate = steps_per_second(task, args.steps, args.repeats)
        ws = task.build(task.sample_scenario(0))
        timestep = ws.model.opt.timestep
        ws.close()
        scenes[name] = {
            "steps_per_s": round(rate, 1),
            "real_time_factor": round(rate * timestep, 2),
            **frame_ms(task, args.repeats),
            **expert_ratio(task, args.seeds),
        }
    print(json.dumps({"benchmark": "sim_tasks2", "mujoco": mujoco.__version__, "repeats": args.repeats, "scenes": scenes}, indent=2))


if __name__ == "__main__":
    main()
