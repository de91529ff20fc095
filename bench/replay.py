"""Replay benchmark: exact-replay wall time / original wall time for reference trials (target
<= 1.1, issue 15), and offline perception replay throughput (frames per second). One trial and
its replay run first, untimed, so imports, the GL context and the sandbox server are warm.

    python bench/replay.py [--tasks needle_lift,...] [--seeds 3] [--baseline TREE]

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

``--baseline TREE`` also replays each original with another tree's replay package (TREE/replay, e.g.
a worktree of main), in the same process, the two replays' order alternating from seed to seed:
``baseline`` holds its figures (and its own work as ``lazy``), ``replay_over_baseline_cpu_time_median``
this tree's replay CPU over the baseline's, so that old and new are measured under the same load.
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


def load_baseline(tree: str) -> dict[str, Any]:
    """Another tree's replay modules (TREE/replay/*.py), imported as sufia.replay.* beside this tree's:
    sys.modules holds them only while they are imported, so each keeps its own submodules."""
    import importlib
    import importlib.util
    import sys

    def ours() -> dict[str, Any]:
        return {k: v for k, v in sys.modules.items() if k == "sufia.replay" or k.startswith("sufia.replay.")}

    saved = ours()
    for name in saved:
        del sys.modules[name]
    try:
        package = Path(tree) / "replay"
        spec = importlib.util.spec_from_file_location("sufia.replay", package / "__init__.py",
                                                      submodule_search_locations=[str(package)])
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules["sufia.replay"] = module
        spec.loader.exec_module(module)
        for name in ("recording", "compare", "runner"):
            importlib.import_module(f"sufia.replay.{name}")
        loaded = ours()
    finally:
        for name in ours():
            del sys.modules[name]
        sys.modules.update(saved)
    return loaded


def own_work_ms(store, trial_id: str, emitted: list[Any], replay_modules: dict[str, Any] | None = None,
                with_decoded: bool = True) -> dict[str, dict[str, float]]:
    """Reading and comparing, without running anything: decoded (the store's reader) vs lazy (replay's;
    ``replay_modules``: another tree's, from load_baseline)."""
    import sys

    modules = replay_modules or sys.modules
    recording = modules["sufia.replay.recording"]
    ReplayComparator = modules["sufia.replay.compare"].ReplayComparator
    # A Recording of this tree is compared as it is (its columns); older trees' comparators take its records.
    takes_recording = "columns" in getattr(recording.Recording, "__dataclass_fields__", {})

    readers = {"lazy": lambda: (lambda r: r if takes_recording else r.records)(recording.read_recording(store, trial_id))}
    if with_decoded:
        readers = {"decoded": lambda: store.read_trial(trial_id).records, **readers}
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
    parser.add_argument("--baseline", default=None, help="another tree whose replay/ to replay each original with too")
    args = parser.parse_args()
    import os

    baseline = load_baseline(args.baseline) if args.baseline else None
    load_before = os.getloadavg()

    from sufia.replay.offline import offline_perception_replay
    from sufia.replay.runner import replay_trial
    from sufia.runner import TrialSpec, run_trial
    from sufia.store.store import Store

    results: dict[str, dict] = {}
    fps: list[float] = []
    replays = {"this": replay_trial}
    if baseline is not None:
        replays["baseline"] = baseline["sufia.replay.runner"].replay_trial
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "store", create=True)
        warm = run_trial(TrialSpec(task=args.tasks.split(",")[0], seed=0), store)
        for replay in replays.values():
            replay(store, warm.id)
        for task in args.tasks.split(","):
            figures = {name: {"ratios": [], "run_ratios": [], "cpu_ratios": [], "cpu": [], "own": [], "identical": 0}
                       for name in replays}
            for seed in range(args.seeds):
                emitted = _Capture()
                started, cpu_started = time.perf_counter(), time.process_time()
                original = run_trial(TrialSpec(task=task, seed=seed), store, extra_sink=emitted)
                original_run_wall, original_cpu = time.perf_counter() - started, time.process_time() - cpu_started
                order = list(replays) if seed % 2 == 0 else list(reversed(replays))
                for name in order:
                    started, cpu_started = time.perf_counter(), time.process_time()
                    report = replays[name](store, original.id)
                    replay_wall, replay_cpu = time.perf_counter() - started, time.process_time() - cpu_started
                    f = figures[name]
                    f["ratios"].append(replay_wall / original.wall_time_s)
                    f["run_ratios"].append(replay_wall / original_run_wall)
                    f["cpu_ratios"].append(replay_cpu / original_cpu)
                    f["cpu"].append(replay_cpu)
                    f["identical"] += int(report.identical)
                    f["own"].append(own_work_ms(store, original.id, emitted.records,
                                                baseline if name == "baseline" else None, with_decoded=name == "this"))
                offline = offline_perception_replay(store, original.id, "sim-segmentation")
                fps.append(offline.frames_per_second)
            results[task] = _figures(figures["this"], args.seeds, ("decoded", "lazy"))
            if baseline is not None:
                results[task]["baseline"] = _figures(figures["baseline"], args.seeds, ("lazy",))
                results[task]["replay_over_baseline_cpu_time_median"] = statistics.median(
                    new / old for new, old in zip(figures["this"]["cpu"], figures["baseline"]["cpu"]))
    print(json.dumps({
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "exact_replay": results,
        "target_replay_ratio": 1.1,
        "offline_perception_frames_per_second_median": statistics.median(fps) if fps else None,
    }, indent=2))


def _figures(f: dict[str, Any], seeds: int, ways: tuple[str, ...]) -> dict[str, Any]:
    return {
        "seeds": seeds,
        "identical": f["identical"],
        "replay_over_original_wall_time_median": statistics.median(f["ratios"]),
        "replay_over_original_wall_time_all": f["ratios"],
        "replay_over_original_run_wall_time_median": statistics.median(f["run_ratios"]),
        "replay_over_original_cpu_time_median": statistics.median(f["cpu_ratios"]),
        "replay_own_work_ms_median": {
            way: {part: statistics.median(o[way][part] for o in f["own"]) for part in ("read", "compare", "total")}
            for way in ways},
    }


if __name__ == "__main__":
    main()
