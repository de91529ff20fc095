"""Milliseconds per detect_object call for each perception module (median), as JSON on stdout.

    python bench/perception.py [--repeats 30]

Frames: the synthetic perception scene (two needles, vessel, shunt, tube on a pad) and the
seed-0 frames of the needle_lift, vessel_dilation and shunt_insertion workspaces. Rendering is
not timed. "median_ms_needle_by_module" is the median over the needle frames.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from sufia.perception.base import get_perception, perception_names
from sufia.perception.synthetic import ArcNeedle, Cylinder, SyntheticScene, render_scene
from sufia.records import CameraFrame


def synthetic_frame() -> CameraFrame:
    return render_scene(
        SyntheticScene(
            needles=(ArcNeedle((0.01, -0.02), yaw=0.7), ArcNeedle((-0.04, 0.03), yaw=2.5, wire_radius=0.0004)),
            cylinders=(
                Cylinder("vessel", (0.04, 0.05), yaw=0.3),
                Cylinder("shunt", (-0.05, -0.05), yaw=1.2, radius=0.002),
                Cylinder("tube", (0.06, -0.06), yaw=-0.4, radius=0.003),
            ),
        )
    )


# Task scenes and the objects queried in each.
TASK_OBJECTS = {"needle_lift": ("needle",), "vessel_dilation": ("vessel",), "shunt_insertion": ("shunt", "tube")}


def task_frames() -> dict[str, CameraFrame]:
    """Seed-0 frames of the task scenes."""
    from sufia.tasks.base import get_task

    frames = {}
    for name in TASK_OBJECTS:
        task = get_task(name)
        with task.build(task.sample_scenario(0)) as workspace:
            frames[name] = workspace.render()
    return frames


def median_ms(module, frame: CameraFrame, object_name: str, repeats: int) -> tuple[float, int]:
    module.detect(frame, object_name)  # warm-up (imports, caches)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        found = module.detect(frame, object_name)
        times.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(times), len(found)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    frames = {"synthetic": synthetic_frame(), **task_frames()}
    results = []
    for frame_name, frame in frames.items():
        objects = ("needle", "vessel", "shunt", "tube") if frame_name == "synthetic" else TASK_OBJECTS[frame_name]
        for module_name in perception_names():
            module = get_perception(module_name)
            for object_name in objects:
                ms, count = median_ms(module, frame, object_name, args.repeats)
                results.append(
                    {"frame": frame_name, "module": module_name, "object": object_name, "median_ms": round(ms, 3), "instances": count}
                )
    per_module = {
        name: round(statistics.median(r["median_ms"] for r in results if r["module"] == name and r["object"] == "needle"), 3)
        for name in perception_names()
    }
    print(json.dumps({"repeats": args.repeats, "median_ms_needle_by_module": per_module, "results": results}, indent=2))


if __name__ == "__main__":
    main()
