"""False-mismatch rate of verify_object on correctly held needles, as JSON on stdout.

    python bench/verify_held.py [--seeds 50] [--variants N1,N2,N3,N4,N5] [--perception sim-segmentation]

For each seed and needle variant: a needle_lift scene; detect the needle (a full view); grasp it
at its first grasp candidate and lift it 30 mm, exactly as the reference planner does through the
same API; then, if the needle is really held (ground truth), verify_object('needle', detected
position + 30 mm up) at the default tolerance (5 mm), once with each verify method on the same
frame content. A mismatch there is false: the needle is where a planner rightly expects it.
Reports per method the false-mismatch rate (target <= 5 % for "registered"), the distance's
median and 95th percentile, per variant, and the wall time per case.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np

from sufia.perception.base import get_perception
from sufia.planner.api import DEFAULT_VERIFY_TOLERANCE_M, VERIFY_METHODS, RobotAPI
from sufia.tasks.base import get_task
from sufia.tasks.needle_lift import PLAN_LIFT_HEIGHT as LIFT_HEIGHT_M
from sufia.tasks.plan_text import APPROACH_HEIGHT_M, GRASP_DEPTH_M


class _Discard:
    def emit(self, record) -> None:
        pass


def _pick(detections):
    with_circle = [d for d in detections if d.circle is not None and d.grasp_candidates]
    return min(with_circle or detections, key=lambda d: float(np.prod(d.dimensions[:2]))) if detections else None


def one_case(task, perception, seed: int, variant: str) -> dict | None:
    scenario = task.sample_scenario(seed, variant)
    with task.build(scenario) as workspace:
        started = time.perf_counter()
        api = RobotAPI(workspace, perception, _Discard(), lambda: time.perf_counter() - started)
        api.printer = lambda _text: None
        needle = _pick(api._observe("needle"))
        if needle is None or not needle.grasp_candidates:
            return {"seed": seed, "variant": variant, "held": False, "why": "not detected"}
        grasp = needle.grasp_candidates[0]
        point = np.asarray(grasp.position, dtype=float)
        api.open_gripper(0)
        api.rotate_gripper(0, float(grasp.yaw))
        api.move_gripper(0, [(point + [0, 0, APPROACH_HEIGHT_M]).tolist()])
        api.move_gripper(0, [(point - [0, 0, GRASP_DEPTH_M]).tolist()])
        api.close_gripper(0)
        api.move_gripper(0, [(point + [0, 0, LIFT_HEIGHT_M]).tolist()])
        if not workspace.holders("needle"):
            return {"seed": seed, "variant": variant, "held": False, "why": "grasp missed"}
        expected = needle.position + [0, 0, LIFT_HEIGHT_M]
        detections = api._observe("needle")  # one frame, both methods
        case = {"seed": seed, "variant": variant, "held": True,
                "partly_occluded": any(d.partly_occluded for d in detections)}
        for method in VERIFY_METHODS:
            api.verify_method = method
            located = [api._where("needle", d)[0] for d in detections]
            distance = min((float(np.linalg.norm(p - expected)) for p in located), default=float("inf"))
            case[method] = distance
        case["wall_s"] = time.perf_counter() - started
        return case


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--variants", default="N1,N2,N3,N4,N5")
    parser.add_argument("--perception", default="sim-segmentation")
    args = parser.parse_args()
    task, perception = get_task("needle_lift"), get_perception(args.perception)
    variants = args.variants.split(",")
    cases = []
    for variant in variants:
        for seed in range(args.seeds):
            cases.append(one_case(task, perception, seed, variant))
            print(f"{variant} seed {seed}: {json.dumps(cases[-1])}", file=sys.stderr, flush=True)
    held = [c for c in cases if c["held"]]
    tolerance = DEFAULT_VERIFY_TOLERANCE_M

    def stats(method: str, subset: list[dict]) -> dict:
        distances = [c[method] for c in subset]
        if not distances:
            return {"n": 0}
        mismatches = sum(1 for d in distances if d > tolerance)
        return {
            "n": len(distances),
            "false_mismatches": mismatches,
            "false_mismatch_rate": mismatches / len(distances),
            "distance_median_mm": 1000 * statistics.median(distances),
            "distance_p95_mm": 1000 * float(np.quantile(distances, 0.95)),
        }

    print(json.dumps({
        "benchmark": "verify_held",
        "perception": args.perception,
        "seeds": args.seeds,
        "variants": variants,
        "tolerance_m": tolerance,
        "cases": len(cases),
        "held": len(held),
        "not_held": [{"seed": c["seed"], "variant": c["variant"], "why": c["why"]} for c in cases if not c["held"]],
        "partly_occluded": sum(1 for c in held if c["partly_occluded"]),
        "methods": {m: stats(m, held) for m in VERIFY_METHODS},
        "by_variant": {v: {m: stats(m, [c for c in held if c["variant"] == v]) for m in VERIFY_METHODS} for v in variants},
        "wall_s_per_case_median": statistics.median(c["wall_s"] for c in held) if held else None,
        "worst_registered": sorted(({"seed": c["seed"], "variant": c["variant"], "mm": round(1000 * c["registered"], 2)}
                                    for c in held), key=lambda c: -c["mm"])[:5],
    }, indent=2))


if __name__ == "__main__":
    main()
