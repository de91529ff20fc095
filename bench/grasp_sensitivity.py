"""Grasp sensitivity: success rate against jaw-yaw error and grasp-point offset, weld rule vs friction.

For each object (needles N1-N5, the vessel rim, the shunt) and seed, one compiled scene per grasp
mode is reused for every grasp (sufia.tasks.grasp_probe.GraspProbe); only the grasp-and-lift
segment is simulated. Prints JSON:

- ``curves[object][mode]``: ``yaw_error_deg`` -> success rate (0..90 in 15 degree steps, offset 0)
  and ``offset_mm`` -> success rate (0..4 mm, yaw error 0);
- ``agreement``: the fraction of sampled grasps on which the weld rule and the friction grasp
  give the same outcome, overall and per object, with the disagreeing samples listed;
- ``targets``: <= 15 degrees >= 95 % success, >= 60 degrees <= 5 %, agreement >= 90 %, per mode;
- ``slips``: engaged grasps lost without opening the jaw (execution failures), per mode;
- ``timing``: median wall seconds per grasp per mode, measured in this run.

    python bench/grasp_sensitivity.py            # 10 seeds (the full run)
    python bench/grasp_sensitivity.py --quick    # 2 seeds
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import mujoco

YAW_ERRORS_DEG = (0, 15, 30, 45, 60, 75, 90)
OFFSETS_MM = (0, 1, 2, 3, 4)
OBJECTS = tuple(("needle", v) for v in ("N1", "N2", "N3", "N4", "N5")) + (("vessel_rim", None), ("shunt", None))
MODES = ("weld", "friction")


def label(probe: str, variant: str | None) -> str:
    return variant if probe == "needle" else probe


def run_case(case: tuple[str, str | None, int, str]) -> list[dict]:
    """Every sampled grasp of one object, seed and mode, on one compiled scene."""
    from sufia.tasks.grasp_probe import GraspProbe

    probe, variant, seed, mode = case
    rows = []
    with GraspProbe(probe, seed, variant, mode) as p:
        samples = [(e, 0) for e in YAW_ERRORS_DEG] + [(0, o) for o in OFFSETS_MM if o]
        for yaw_deg, offset_mm in samples:
            started = time.perf_counter()
            result = p.run(math.radians(yaw_deg), offset_mm / 1000)
            rows.append({"object": label(probe, variant), "seed": seed, "mode": mode, "yaw_error_deg": yaw_deg,
                         "offset_mm": offset_mm, "success": result.success, "slipped": result.slipped,
                         "reason": result.reason, "wall_s": time.perf_counter() - started})
    return rows


def rate(rows: list[dict]) -> float | None:
    return round(sum(r["success"] for r in rows) / len(rows), 3) if rows else None


def summarise(rows: list[dict], seeds: int) -> dict:
    curves: dict = {}
    for obj in sorted({r["object"] for r in rows}):
        curves[obj] = {}
        for mode in MODES:
            mine = [r for r in rows if r["object"] == obj and r["mode"] == mode]
            curves[obj][mode] = {
                "yaw_error_deg": {str(e): rate([r for r in mine if r["yaw_error_deg"] == e and r["offset_mm"] == 0]) for e in YAW_ERRORS_DEG},
                "offset_mm": {str(o): rate([r for r in mine if r["offset_mm"] == o and r["yaw_error_deg"] == 0]) for o in OFFSETS_MM},
            }
    def key(r):
        return (r["object"], r["seed"], r["yaw_error_deg"], r["offset_mm"])

    by_mode = {mode: {key(r): r for r in rows if r["mode"] == mode} for mode in MODES}
    common = sorted(set(by_mode["weld"]) & set(by_mode["friction"]))
    agree = [k for k in common if by_mode["weld"][k]["success"] == by_mode["friction"][k]["success"]]
    per_object = {}
    for obj in curves:
        mine = [k for k in common if k[0] == obj]
        per_object[obj] = round(sum(k in agree for k in mine) / len(mine), 3) if mine else None
    disagreements = [
        {"object": k[0], "seed": k[1], "yaw_error_deg": k[2], "offset_mm": k[3],
         "weld": by_mode["weld"][k]["reason"], "friction": by_mode["friction"][k]["reason"]}
        for k in common if k not in agree
    ]
    overall_agreement = round(len(agree) / len(common), 3) if common else None
    targets = {}
    for mode in MODES:
        mine = [r for r in rows if r["mode"] == mode and r["offset_mm"] == 0]
        small = rate([r for r in mine if r["yaw_error_deg"] <= 15])
        large = rate([r for r in mine if r["yaw_error_deg"] >= 60])
        # Not a target: shows how much of the >= 60 figure is the 60 degree column, where the squeeze
        # turns a free needle square (in both modes) before it is lifted.
        beyond = rate([r for r in mine if r["yaw_error_deg"] >= 75])
        targets[mode] = {"yaw_le_15_success": small, "yaw_le_15_target_met": small is not None and small >= 0.95,
                         "yaw_ge_60_success": large, "yaw_ge_60_target_met": large is not None and large <= 0.05,
                         "yaw_ge_75_success": beyond}
    targets["agreement"] = overall_agreement
    targets["agreement_target_met"] = overall_agreement is not None and overall_agreement >= 0.90
    return {
        "seeds": seeds,
        "samples_per_mode": {mode: sum(r["mode"] == mode for r in rows) for mode in MODES},
        "curves": curves,
        "agreement": {"overall": overall_agreement, "per_object": per_object, "disagreements": disagreements},
        "targets": targets,
        "slips": {mode: sum(r["slipped"] and not r["success"] for r in rows if r["mode"] == mode) for mode in MODES},
        "timing": {mode: {"median_wall_s_per_grasp": round(statistics.median([r["wall_s"] for r in rows if r["mode"] == mode]), 4)}
                   for mode in MODES},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds instead of 10")
    parser.add_argument("--seeds", type=int, default=None, help="number of seeds (default 10, --quick 2)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (the machine is shared: default 1)")
    args = parser.parse_args(argv)
    seeds = args.seeds or (2 if args.quick else 10)
    if seeds < 1 or args.workers < 1:
        print("error: --seeds and --workers must be >= 1", file=sys.stderr)
        return 2
    cases = [(probe, variant, seed, mode) for probe, variant in OBJECTS for seed in range(seeds) for mode in MODES]
    started = time.perf_counter()
    rows: list[dict] = []
    if args.workers == 1:
        for case in cases:
            rows.extend(run_case(case))
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for result in pool.map(run_case, cases):
                rows.extend(result)
    document = summarise(rows, seeds)
    document["wall_s"] = round(time.perf_counter() - started, 1)
    document["mujoco"] = mujoco.__version__
    print(json.dumps(document, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
