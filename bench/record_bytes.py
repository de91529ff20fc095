"""Same records, same bytes, across checkouts; and the recorder's own CPU on real trials' records.

    python bench/record_bytes.py --capture calls.pkl [--tasks ...] [--seeds 2]
    python bench/record_bytes.py --rewrite calls.pkl [--repeats 5]     # with each checkout's python

--capture runs reference trials (default video and none) and pickles every call the recorder got
(header, attachments, records, video frames, outcome). --rewrite writes each capture again with
this checkout's recorder into a fresh store and prints one JSON document: each file's sha256 (equal
across checkouts = the same bytes) and the median process CPU of recording it (enter, emits, finish;
the writer thread included). A live trial's file differs from run to run only by its trial id, start
time and wall times, which is why the records are captured once and written by each checkout.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import inspect
import json
import os
import pickle
import statistics
import tempfile
import time
from pathlib import Path

TASKS = "needle_lift,needle_handover,vessel_dilation,shunt_insertion"


def capture(out: Path, tasks: list[str], seeds: int) -> None:
    from sufia.runner import TrialSpec, run_trial
    from sufia.store import recorder as recorder_module
    from sufia.store.store import Store

    cls = recorder_module.TrialRecorder
    originals = {name: getattr(cls, name) for name in ("__enter__", "emit", "write_video_frame", "finish")}
    current: dict = {}

    def enter(self):
        current["start"] = (self.header, dict(self.attachments))
        return originals["__enter__"](self)

    def emit(self, record):
        current["calls"].append(("emit", copy.deepcopy(record)))
        return originals["emit"](self, record)

    def video(self, *args):
        current["calls"].append(("video", args))
        return originals["write_video_frame"](self, *args)

    def finish(self, outcome):
        current["calls"].append(("finish", outcome))
        return originals["finish"](self, outcome)

    for name, patched in (("__enter__", enter), ("emit", emit), ("write_video_frame", video), ("finish", finish)):
        setattr(cls, name, patched)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(Path(tmp) / "store", create=True)
        for task in tasks:
            for seed in range(seeds):
                for rate in (None, 0.0):
                    current.clear()
                    current["calls"] = []
                    spec = TrialSpec(task=task, seed=seed) if rate is None else TrialSpec(task=task, seed=seed,
                                                                                          video_rate_hz=rate)
                    run_trial(spec, store)
                    runs.append((f"{task}-{seed}-video{spec.video_rate_hz:g}", current["start"], current["calls"]))
    for name, original in originals.items():
        setattr(cls, name, original)
    out.write_bytes(pickle.dumps(runs))
    print(json.dumps({"captured": [name for name, _start, _calls in runs], "file": str(out)}))


def rewrite(path: Path, repeats: int) -> None:
    from sufia.store import recorder as recorder_module
    from sufia.store.store import Store

    runs = pickle.loads(path.read_bytes())
    result: dict = {"recorder": recorder_module.__file__, "load_average_1min_at_start": round(os.getloadavg()[0], 2),
                    "writer_thread_option": "writer_thread" in inspect.signature(recorder_module.TrialRecorder).parameters,
                    "trials": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (header, attachments), calls in runs:
            cpu = []
            digest = ""
            for n in range(repeats + 1):  # the first run of each is a warm-up
                store = Store.open(Path(tmp) / f"{name}-{n}", create=True)  # the same trial id in each store
                c0 = time.process_time()
                with store.recorder(header, attachments) as rec:
                    for kind, arg in calls:
                        if kind == "emit":
                            rec.emit(arg)
                        elif kind == "video":
                            rec.write_video_frame(*arg)
                        else:
                            rec.finish(arg)
                cpu.append(time.process_time() - c0)
                digest = hashlib.sha256(rec.path.read_bytes()).hexdigest()
                store.close()
            result["trials"][name] = {"sha256": digest, "recorder_cpu_ms_median": round(statistics.median(cpu[1:]) * 1e3, 1)}
    result["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--capture", type=Path, help="run trials and pickle the recorder's calls here")
    group.add_argument("--rewrite", type=Path, help="write a capture again; print sha256s and recorder CPU")
    parser.add_argument("--tasks", default=TASKS)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if args.capture:
        capture(args.capture, args.tasks.split(","), args.seeds)
    else:
        rewrite(args.rewrite, args.repeats)


if __name__ == "__main__":
    main()
