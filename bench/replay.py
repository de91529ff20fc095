"""Replay benchmark: exact-replay wall time / original wall time for reference trials (target
<= 1.1, issue 15), and offline perception replay throughput (frames per second). One trial and
its replay run first, untimed, so imports, the GL context and the sandbox server are warm.

    python bench/replay.py [--tasks needle_lift,...] [--seeds 3]

Prints one JSON document. Figures are medians over seeds, measured in this one run:

- ``replay_over_original_wall_time``: the replay's wall time (replay_trial, end to end) over the
  original's recorded ``wall_time_s`` (from opening its recorder to the end of its planner loop:
  without building the scene or finishing the file, which the replay's figure includes);
- ``replay_over_original_run_wall_time``: the same replay wall time over the original's
  run_trial end to end (building and finishing included, as a user waits for either);
- ``replay_over_original_cpu_time``: replay_trial over the original's run_trial in this
  process's CPU time (the sandbox worker's is in neither), steadier than wall times on a shared machine;
- ``replay_own_work_ms``: what replay does beyond running a trial, on the recorded file and the
  records the original emitted: reading the file and comparing every record, with the file's
  records all decoded by the store's reader (``decoded``, how replay read before) and as replay
  reads them now (``lazy``: sensor records compared as bytes, decoded only where they differ).
  Best of 5 per trial, CPU time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any


class _Capture:
    """Keeps the records a trial emits, in emission order (what its replay emits again)."""

    def __init__(self) -> None:
        self.records: list[Any] = []

    def emit(self, record: Any) -> None:
        self.records.append(record)


def _best_cpu(work, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.process_time()
        work()
        best = min(best, time.process_time() - started)
    return best


def own_work_ms(store, trial_id: str, emitted: list[Any]) -> dict[str, dict[str, float]]:
    """Reading and comparing, without running anything: decoded (the store's reader) vs lazy (replay's)."""
    from sufia.replay.compare import ReplayComparator
    from sufia.replay.recording import read_recording

    readers = {"decoded": lambda: store.read_trial(trial_id).records,
               "lazy": lambda: read_recording(store, trial_id).records}
    figures = {}
    for name, read in readers.items():
        records = read()

        def compare(records=records) -> None:
            comparator = ReplayComparator(records)
            for record in emitted:
                comparator.emit(record)
            if comparator.finish() is not None:
                raise AssertionError(f"{trial_id}: {comparator.divergence}")

        read_s, compare_s = _best_cpu(read), _best_cpu(compare)
        figures[name] = {"read": round(read_s * 1e3, 2), "compare": round(compare_s * 1e3, 2),
                         "total": round((read_s + compare_s) * 1e3, 2)}
    return figures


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
            ratios, run_ratios, cpu_ratios, own, identical = [], [], [], [], 0
            for seed in range(args.seeds):
                emitted = _Capture()
                started, cpu_started = time.perf_counter(), time.process_time()
                original = run_trial(TrialSpec(task=task, seed=seed), store, extra_sink=emitted)
                original_run_wall, original_cpu = time.perf_counter() - started, time.process_time() - cpu_started
                started, cpu_started = time.perf_counter(), time.process_time()
                report = replay_trial(store, original.id)
                replay_wall, replay_cpu = time.perf_counter() - started, time.process_time() - cpu_started
                ratios.append(replay_wall / original.wall_time_s)
                run_ratios.append(replay_wall / original_run_wall)
                cpu_ratios.append(replay_cpu / original_cpu)
                identical += int(report.identical)
                own.append(own_work_ms(store, original.id, emitted.records))
                offline = offline_perception_replay(store, original.id, "sim-segmentation")
                fps.append(offline.frames_per_second)
            results[task] = {
                "seeds": args.seeds,
                "identical": identical,
                "replay_over_original_wall_time_median": statistics.median(ratios),
                "replay_over_original_wall_time_all": ratios,
                "replay_over_original_run_wall_time_median": statistics.median(run_ratios),
                "replay_over_original_cpu_time_median": statistics.median(cpu_ratios),
                "replay_own_work_ms_median": {
                    way: {part: statistics.median(o[way][part] for o in own) for part in ("read", "compare", "total")}
                    for way in ("decoded", "lazy")},
            }
    print(json.dumps({
        "exact_replay": results,
        "target_replay_ratio": 1.1,
        "offline_perception_frames_per_second_median": statistics.median(fps) if fps else None,
    }, indent=2))


if __name__ == "__main__":
    main()
