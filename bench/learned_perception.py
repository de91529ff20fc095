"""The shipped `learned` perception module on every needle variant: found rate and box-centre error.

    nice -n 10 python bench/learned_perception.py [--seeds 10] [--modules learned,sim-segmentation,color]

Frames: the initial endoscope frame of needle_lift for N1-N5 and seeds 0..seeds-1 (the shipped
model was trained on seeds 100+ only, scripts/train_learned.sh). Ground truth, as in
tests/test_perception_tasks.py: the needle body origin for the semicircles N1-N3 (the centre of
their centreline's box), the tightest box of the true centreline for the irregular N4-N5. A needle
is found when the module reports at least one; its error is that of the nearest detection, and
"extra" counts detections more than 10 mm from the needle (false instances a planner could pick).
Target (issue 14): learned median <= 2 mm and >= 95 % found. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from sufia.perception.base import get_perception
from sufia.perception.geometry import oriented_box
from sufia.tasks.base import get_task
from sufia.tasks.needles import VARIANTS, needle_spec

SEMICIRCLES = ("N1", "N2", "N3")
TARGET_MEDIAN_M = 0.002
TARGET_FOUND = 0.95
EXTRA_DISTANCE_M = 0.01


def needle_truth(workspace, variant: str) -> np.ndarray:
    pose = workspace.object_pose("needle")
    if variant in SEMICIRCLES:
        return np.asarray(pose.position, dtype=float)
    spec = needle_spec(variant)
    centreline = np.vstack([spec.point_at(t)[0] for t in np.linspace(0.0, 1.0, 1500)])
    return oriented_box(pose.position + centreline @ workspace.object_rotation("needle").T).centre


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--modules", default="learned,sim-segmentation,color")
    args = parser.parse_args()
    modules = {name: get_perception(name) for name in args.modules.split(",")}
    task = get_task("needle_lift")
    errors: dict[str, dict[str, list[float | None]]] = {m: {v: [] for v in VARIANTS} for m in modules}
    milliseconds: dict[str, list[float]] = {m: [] for m in modules}
    extra: dict[str, int] = {m: 0 for m in modules}
    for variant in VARIANTS:
        for seed in range(args.seeds):
            with task.build(task.sample_scenario(seed, variant)) as workspace:
                frame, truth = workspace.render(), needle_truth(workspace, variant)
            for name, module in modules.items():
                started = time.perf_counter()
                found = module.detect(frame, "needle")
                milliseconds[name].append((time.perf_counter() - started) * 1000)
                extra[name] += sum(float(np.linalg.norm(d.position - truth)) > EXTRA_DISTANCE_M for d in found)
                errors[name][variant].append(
                    min(float(np.linalg.norm(d.position - truth)) for d in found) if found else None)
    result: dict = {"seeds": args.seeds, "variants": list(VARIANTS), "modules": {}}
    for name in modules:
        every = [e for per in errors[name].values() for e in per]
        measured = [e for e in every if e is not None]
        per_variant = {
            v: {"found": sum(e is not None for e in per) / len(per),
                "median_error_mm": round(1000 * statistics.median([e for e in per if e is not None]), 3)
                if any(e is not None for e in per) else None,
                "max_error_mm": round(1000 * max(e for e in per if e is not None), 3) if any(e is not None for e in per) else None}
            for v, per in errors[name].items()}
        median = statistics.median(measured) if measured else None
        found = len(measured) / len(every)
        result["modules"][name] = {
            "found": round(found, 4), "median_error_mm": None if median is None else round(1000 * median, 3),
            "median_detect_ms": round(statistics.median(milliseconds[name]), 1), "extra_detections": extra[name],
            "by_variant": per_variant,
            "meets_target": median is not None and median <= TARGET_MEDIAN_M and found >= TARGET_FOUND,
        }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
