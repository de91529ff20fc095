"""The recorder's own CPU on a real trial's records, without the simulator; prints one JSON document.

    python bench/recorder_replay.py [--task needle_lift] [--seed 0] [--video-rate 0] [--repeats 10]

Runs one reference trial to capture what it hands the recorder (header, attachments, every emit and
video frame, the outcome), then feeds exactly that to a fresh recorder ``--repeats`` times, inline and
with the writer thread, and reports medians: the caller's thread CPU by record type, in __enter__
and finish, the writer thread's CPU, and wall time. Without the simulator beside it the figure is
steadier than the trial-level overhead of bench/record.py on a shared machine, and it runs on any
checkout with the same recorder API, so the same command on two checkouts compares them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from sufia.store.store import Store


class _Capture:
    """A store whose recorder passes everything on to the real one and keeps a copy."""

    def __init__(self, store: Store) -> None:
        self.store, self.calls = store, []
        self.new_trial_id = store.new_trial_id

    def recorder(self, header, attachments=None, **options):
        real, calls = self.store.recorder(header, attachments, **options), self.calls
        calls.append(("start", header, dict(attachments or {})))

        class Recorder:
            def __enter__(self):
                real.__enter__()
                return self

            def __exit__(self, *exc):
                return real.__exit__(*exc)

            def emit(self, record):
                calls.append(("emit", record))
                real.emit(record)

            def write_video_frame(self, *args):
                calls.append(("video", args))
                real.write_video_frame(*args)

            def finish(self, outcome):
                calls.append(("finish", outcome))
                return real.finish(outcome)

        return Recorder()


def capture(task: str, seed: int, video_rate_hz: float | None, root: Path) -> list[tuple]:
    from sufia.runner import TrialSpec, run_trial

    spec = TrialSpec(task=task, seed=seed) if video_rate_hz is None else TrialSpec(task=task, seed=seed,
                                                                                    video_rate_hz=video_rate_hz)
    target = _Capture(Store.open(root / "capture", create=True))
    run_trial(spec, target)
    return target.calls


def replay(calls: list[tuple], store: Store, trial_id: str, writer_thread: bool) -> dict[str, float]:
    """One replay of the captured calls; seconds of the caller's thread CPU by part, and totals."""
    from sufia.store import write_queue

    spent: Counter[str] = Counter()
    writer_cpu = [0.0]
    run = write_queue.WriteQueue._run

    def timed_run(queue) -> None:
        c0 = time.thread_time()
        try:
            run(queue)
        finally:
            writer_cpu[0] += time.thread_time() - c0

    write_queue.WriteQueue._run = timed_run  # type: ignore[method-assign]
    try:
        _, header, attachments = calls[0]
        header = header.model_copy(update={"trial_id": trial_id})
        wall0, total0 = time.perf_counter(), time.thread_time()
        recorder = store.recorder(header, attachments, writer_thread=writer_thread)
        recorder.__enter__()
        spent["enter"] += time.thread_time() - total0
        for call in calls[1:]:
            c0 = time.thread_time()
            if call[0] == "emit":
                recorder.emit(call[1])
                spent[f"emit {type(call[1]).__name__}"] += time.thread_time() - c0
            elif call[0] == "video":
                recorder.write_video_frame(*call[1])
                spent["video frame"] += time.thread_time() - c0
            elif call[0] == "finish":
                recorder.finish(call[1])
                spent["finish"] += time.thread_time() - c0
        recorder.__exit__(None, None, None)
        spent["caller thread total"] = time.thread_time() - total0
        spent["wall"] = time.perf_counter() - wall0
    finally:
        write_queue.WriteQueue._run = run  # type: ignore[method-assign]
    spent["writer thread total"] = writer_cpu[0]
    return dict(spent)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="needle_lift")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--video-rate", type=float, default=None, help="default: the recording default")
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        calls = capture(args.task, args.seed, args.video_rate, root)
        store = Store.open(root / "replay", create=True)
        results: dict[str, Any] = {}
        for mode, threaded in (("inline", False), ("writer_thread", True)):
            replay(calls, store, f"warm-{mode}", threaded)
        runs: dict[str, list[dict[str, float]]] = defaultdict(list)
        for n in range(args.repeats):  # the two modes alternate, so drifting load hits both alike
            for mode, threaded in (("inline", False), ("writer_thread", True)):
                runs[mode].append(replay(calls, store, f"{mode}-{n}", threaded))
        for mode, rows in runs.items():
            keys = sorted({k for row in rows for k in row})
            results[mode] = {f"{k.replace(' ', '_')}_ms_median": round(statistics.median(r.get(k, 0.0) for r in rows) * 1e3, 2)
                             for k in keys}
        store.close()
    counts = Counter(type(c[1]).__name__ for c in calls if c[0] == "emit")
    print(json.dumps({"benchmark": "recorder_replay", "task": args.task, "seed": args.seed,
                      "video_rate_hz": args.video_rate, "repeats": args.repeats, "records": dict(counts),
                      "video_frames": sum(1 for c in calls if c[0] == "video"),
                      "machine": {"cpus": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 2)},
                      **results}, indent=2))


if __name__ == "__main__":
    main()
