"""Replay benchmark: exact-replay wall time / original wall time for reference trials (target
<= 1.1, issue 15), and offline perception replay throughput (frames per second). One trial and
its replay run first, untimed, so imports, the GL context and the sandbox server are warm.

    python bench/replay.py [--tasks needle_lift,...] [--seeds 3]

Prints one JSON document. Figures are medians over seeds, measured in this one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="needle_lift,needle_handover,vessel_dilation,shunt_insertion")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()

    from sufia.replay.offline import offline_perception_replay
    from sufia.replay.runner import replay_trial
    from sufia.runner import TrialSpec, run_trial
    from sufia.store.store import Store

    results: dict[str, dict] = {}
    fps: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "store", create=True)
        warm = run_trial(TrialSpec(task=args.tasks.split(",")[0], seed=0), store)
        replay_trial(store, warm.id)
        for task in args.tasks.split(","):
            ratios, identical = [], 0
            for seed in range(args.seeds):
                original = run_trial(TrialSpec(task=task, seed=seed), store)
                started = time.perf_counter()
                report = replay_trial(store, original.id)
                replay_wall = time.perf_counter() - started
                ratios.append(replay_wall / original.wall_time_s)
                identical += int(report.identical)
                offline = offline_perception_replay(store, original.id, "sim-segmentation")
                fps.append(offline.frames_per_second)
            results[task] = {
                "seeds": args.seeds,
                "identical": identical,
                "replay_over_original_wall_time_median": statistics.median(ratios),
                "replay_over_original_wall_time_all": ratios,
            }
    print(json.dumps({
        "exact_replay": results,
        "target_replay_ratio": 1.1,
        "offline_perception_frames_per_second_median": statistics.median(fps) if fps else None,
    }, indent=2))


if __name__ == "__main__":
    main()
