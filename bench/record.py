"""Benchmark of the trial store; prints one JSON document.

    python bench/record.py [--quick]

Figures: MCAP write throughput (MB/s of message payload and of file), file size per simulated
second of a typical record stream, per-record emit cost by record type, recording cost per
simulated second, and `trial ls` latency over an index of 10,000 trials (Store.trials() and the
CLI end to end). All medians are measured in this one run.

``measure_recording_overhead(run_one, store)`` gives the trial-level overhead figure (the same
trial with recording on and off, as a ratio); main() applies it to a reference needle-lift trial
through sufia.runner.run_trial.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

from sufia.records import NullSink
from sufia.store.store import Store
from sufia.store.summary import TrialSummary
from sufia.store.synthetic import SCENE_XML, StreamConfig, make_header, make_outcome, record_stream

TYPICAL = StreamConfig(duration_s=10.0, frame_rate_hz=1.0)  # 50 Hz arms and tf, 10 Hz checkpoints, 1 Hz frames


def median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def bench_write(root: Path, config: StreamConfig, repeats: int) -> dict:
    store = Store.open(root / "write", create=True)
    records = list(record_stream(config, seed=1))
    walls, payloads, sizes, per_type = [], [], [], defaultdict(list)
    for i in range(repeats):
        header = make_header(f"bench-{i}")
        start = time.perf_counter()
        with store.recorder(header, {"scene.xml": SCENE_XML}) as rec:
            for record in records:
                t0 = time.perf_counter()
                rec.emit(record)
                per_type[type(record).__name__].append(time.perf_counter() - t0)
            summary = rec.finish(make_outcome(records, config.duration_s))
        walls.append(time.perf_counter() - start)
        payloads.append(rec.bytes_written)
        sizes.append((store.path / summary.file).stat().st_size)
    wall = median(walls)
    emit_us = {name: round(median(times) * 1e6, 1) for name, times in sorted(per_type.items())}
    per_sim_second = sum(median(per_type[type(r).__name__]) for r in records) / config.duration_s
    store.close()
    return {
        "stream": {"sim_seconds": config.duration_s, "records": len(records), "frame_rate_hz": config.frame_rate_hz,
                   "resolution": config.resolution},
        "trial_write_wall_s_median": round(wall, 4),
        "payload_throughput_MBps": round(median(payloads) / wall / 1e6, 1),
        "file_throughput_MBps": round(median(sizes) / wall / 1e6, 1),
        "file_MB_per_sim_second": round(median(sizes) / config.duration_s / 1e6, 3),
        "compression_ratio": round(median(payloads) / median(sizes), 2),
        "emit_cost_us_median_by_record": emit_us,
        "recording_cost_ms_per_sim_second": round(per_sim_second * 1e3, 2),
    }


def fill_index(store: Store, n: int) -> None:
    from sufia.store.index import TrialRow

    template = dict(task="needle_lift", seed=0, variant="N1", model="reference", provider="scripted", model_id="reference",
                    scripted=True, perception="sim-segmentation", surgeon="scripted", prompt_sha256="0" * 64,
                    scene_sha256="0" * 64, success=True, outcome="success", failure_mode=None, reason="lifted",
                    planning_steps=8, llm_calls=2, errors=0, prompt_tokens=1600, completion_tokens=120,
                    llm_latency_s=1.1, sim_time_s=12.0, wall_time_s=20.0, host="bench", operator="bench",
                    file_sha256="0" * 64, status="complete", imported=False, parent_id=None, changes={},
                    versions={"sufia": "0.1.0"}, chain_head="0" * 64, message_count=1000, instruction="")
    tasks = ("needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion")
    rows = []
    for i in range(n):
        trial_id = f"20261213T000000{i:06d}Z-bench"
        outcome = ("success", "failure", "transferred")[i % 3]
        rows.append(dict(template, id=trial_id, file=f"trials/{trial_id}.mcap", task=tasks[i % 4], seed=i,
                         model=("reference", "gpt-4-turbo", "mixtral")[i % 3], outcome=outcome,
                         success=outcome == "success", started_at=f"2026-12-13T00:00:{i % 60:02d}Z"))
    TrialSummary.model_validate({k: rows[0][k] for k in TrialSummary.model_fields})  # rows are valid summaries
    with store.index._write() as conn:  # one transaction: this is set-up, not the figure measured
        conn.execute(TrialRow.__table__.insert(), rows)


def bench_ls(root: Path, n: int, repeats: int) -> dict:
    store = Store.open(root / "ls", create=True)
    fill_index(store, n)
    all_times, task_times = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        trials = store.trials()
        all_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        store.trials(task="needle_lift", outcome="success")
        task_times.append(time.perf_counter() - t0)
    assert len(trials) == n
    store.close()
    cli = [sys.executable, "-c", "from sufia.cli.main import main; main()", "trial", "ls", "--store", str(root / "ls"),
           "--format", "json"]
    startup = [sys.executable, "-c", "import sufia.cli.main"]
    cli_times, startup_times = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run(cli, check=True, stdout=subprocess.DEVNULL)
        cli_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        subprocess.run(startup, check=True)
        startup_times.append(time.perf_counter() - t0)
    return {
        "index_trials": n,
        "store_trials_all_ms_median": round(median(all_times) * 1e3, 1),
        "store_trials_filtered_ms_median": round(median(task_times) * 1e3, 1),
        "cli_trial_ls_json_ms_median": round(median(cli_times) * 1e3, 1),
        "cli_python_import_ms_median": round(median(startup_times) * 1e3, 1),
        "target_ms": 200,
    }


class _NullRecorder:
    """Recording off: the recorder's life cycle, nothing written."""

    def __enter__(self) -> _NullRecorder:
        return self

    def __exit__(self, *_exc) -> bool:
        return False

    def emit(self, record) -> None:
        NullSink().emit(record)

    def finish(self, outcome):
        return outcome


class NullStore:
    """A store that records nothing, for the recording-off half of the overhead figure."""

    new_trial_id = staticmethod(Store.new_trial_id)

    def recorder(self, header, attachments=None, **_options) -> _NullRecorder:
        return _NullRecorder()


def measure_recording_overhead(run_one: Callable[[object], object], store: Store, repeats: int = 3,
                               threaded_store: object | None = None) -> dict:
    """The same trial with recording off (NullStore) and on (the real store), as a ratio of median wall times.

    ``run_one(store_like)`` must run one complete, deterministic trial against ``store_like``
    (anything with new_trial_id() and recorder(header, attachments)). Runs alternate off/on (and
    on with the recorder's writer thread, when ``threaded_store`` is given: the same store).
    """
    targets = {"off": NullStore(), "on": store}
    if threaded_store is not None:
        targets["thread"] = threaded_store
    wall: dict[str, list[float]] = {name: [] for name in targets}
    cpu: dict[str, list[float]] = {name: [] for name in targets}
    # Warm-up, both ways: imports, scene compilation caches, and the recorder's one-time work in a
    # process (rosbags generates its serializers on the first recorded trial, ~40 ms), which is
    # start-up, not the per-trial overhead measured here.
    run_one(NullStore())
    run_one(store)
    for _ in range(repeats):
        for name, target in targets.items():
            t0, c0 = time.perf_counter(), time.process_time()
            run_one(target)
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    off, on, off_cpu, on_cpu = wall["off"], wall["on"], cpu["off"], cpu["on"]
    result = {"off_s_median": round(median(off), 3), "on_s_median": round(median(on), 3),
              "ratio": round(median(on) / median(off), 3),
              "cpu_ratio": round(median(on_cpu) / median(off_cpu), 3),  # process CPU: steadier on a shared machine
              "ratio_of_fastest": round(min(on) / min(off), 3),  # less sensitive to other load on the machine
              "target_ratio": 1.10, "repeats": repeats}
    if threaded_store is not None:
        result.update(thread_s_median=round(median(wall["thread"]), 3),
                      thread_ratio=round(median(wall["thread"]) / median(off), 3),
                      thread_cpu_ratio=round(median(cpu["thread"]) / median(off_cpu), 3))
    return result


class ThreadedStore:
    """The real store, its recorder with a writer thread (store/write_queue.py)."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self.new_trial_id = store.new_trial_id

    def recorder(self, header, attachments=None, **options):
        return self.store.recorder(header, attachments, writer_thread=True, **options)


def _has_writer_thread_option() -> bool:
    import inspect

    from sufia.store.recorder import TrialRecorder

    return "writer_thread" in inspect.signature(TrialRecorder).parameters


def bench_trial_overhead(root: Path, repeats: int, task: str = "needle_lift", seed: int = 0,
                         video_rate_hz: float | None = None, threaded: bool = False) -> dict | None:
    """Recording overhead of a real reference trial (needs sufia.runner: the simulator and planner).
    ``video_rate_hz`` None = the default endoscope video rate; 0 = no video stream. ``threaded``: also
    the recorder with its writer thread (where this checkout has the option)."""
    try:
        from sufia.runner import TrialSpec, run_trial
    except ImportError:
        return None
    store = Store.open(root / f"overhead-{task}-{seed}-{video_rate_hz}", create=True)
    spec = TrialSpec(task=task, seed=seed) if video_rate_hz is None else TrialSpec(task=task, seed=seed,
                                                                                    video_rate_hz=video_rate_hz)
    threaded_store = ThreadedStore(store) if threaded and _has_writer_thread_option() else None
    result = measure_recording_overhead(lambda target: run_trial(spec, target), store, repeats, threaded_store)
    recorded = store.trials()[-1]
    result.update(task=task, seed=seed, sim_time_s=recorded.sim_time_s, video_rate_hz=spec.video_rate_hz,
                  file_MB=round((store.path / recorded.file).stat().st_size / 1e6, 3))
    store.close()
    return result


def recorder_cpu_split(task: str, seed: int, video_rate_hz: float | None, root: Path, repeats: int = 3) -> dict | None:
    """Where recording's CPU goes in a real trial: the caller's (simulator's) thread inside the recorder's
    methods, and the writer thread (where this checkout has one: it is then used). Medians over ``repeats`` trials."""
    try:
        from sufia.runner import TrialSpec, run_trial
    except ImportError:
        return None
    import sufia.store.recorder as recorder_module

    try:
        from sufia.store import write_queue
    except ImportError:  # a checkout without the writer thread
        write_queue = None  # type: ignore[assignment]
    caller, writer = [0.0], [0.0]
    cls = recorder_module.TrialRecorder
    originals = {name: getattr(cls, name) for name in ("__enter__", "emit", "write_video_frame", "finish")}

    def timed(original):
        def method(*args, **kwargs):
            c0 = time.thread_time()
            try:
                return original(*args, **kwargs)
            finally:
                caller[0] += time.thread_time() - c0
        return method

    run_queue = write_queue.WriteQueue._run if write_queue is not None else None

    def timed_run(queue) -> None:
        c0 = time.thread_time()
        try:
            run_queue(queue)
        finally:
            writer[0] += time.thread_time() - c0

    store = Store.open(root / f"split-{task}-{seed}-{video_rate_hz}", create=True)
    spec = TrialSpec(task=task, seed=seed) if video_rate_hz is None else TrialSpec(task=task, seed=seed,
                                                                                    video_rate_hz=video_rate_hz)
    rows = []
    try:
        for name, original in originals.items():
            setattr(cls, name, timed(original))
        if write_queue is not None:
            write_queue.WriteQueue._run = timed_run  # type: ignore[method-assign]
        target = ThreadedStore(store) if write_queue is not None and _has_writer_thread_option() else store
        run_trial(spec, target)
        for _ in range(repeats):
            caller[0] = writer[0] = 0.0
            c0 = time.process_time()
            run_trial(spec, target)
            rows.append((caller[0], writer[0], time.process_time() - c0))
    finally:
        for name, original in originals.items():
            setattr(cls, name, original)
        if write_queue is not None:
            write_queue.WriteQueue._run = run_queue  # type: ignore[method-assign]
        store.close()
    return {"task": task, "seed": seed, "video_rate_hz": spec.video_rate_hz,
            "caller_thread_recorder_cpu_s_median": round(median([r[0] for r in rows]), 4),
            "writer_thread_cpu_s_median": round(median([r[1] for r in rows]), 4),
            "trial_process_cpu_s_median": round(median([r[2] for r in rows]), 4)}


def bench_overhead_over_seeds(root: Path, task: str, seeds: int, repeats: int, video_rate_hz: float | None) -> dict:
    """bench_trial_overhead for seeds 0..seeds-1; the medians over seeds of each seed's ratios."""
    runs = [bench_trial_overhead(root, repeats, task, seed, video_rate_hz, threaded=True) for seed in range(seeds)]
    found = [r for r in runs if r is not None]
    keys = ("ratio", "cpu_ratio", "ratio_of_fastest", "thread_ratio", "thread_cpu_ratio")
    medians = {f"{key}_median_over_seeds": round(median([r[key] for r in found]), 3)
               for key in keys if found and all(key in r for r in found)}
    return {"task": task, "seeds": seeds, "video_rate_hz": found[0]["video_rate_hz"] if found else video_rate_hz,
            **medians, "per_seed": found}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats and a 1,000-trial index")
    parser.add_argument("--overhead-only", action="store_true",
                        help="only the trial-level recording overhead, over --seeds seeds, with and without video "
                             "(and with the writer thread)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds for --overhead-only")
    parser.add_argument("--task", default="needle_lift", help="task for --overhead-only")
    parser.add_argument("--repeats", type=int, default=3, help="off/on pairs per seed for --overhead-only")
    args = parser.parse_args()
    repeats = 2 if args.quick else 5
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if args.overhead_only:
            load = round(os.getloadavg()[0], 2)
            overhead = {"machine": {"cpus": os.cpu_count(), "load_average_1min_at_start": load},
                        "without_video": bench_overhead_over_seeds(root, args.task, args.seeds, args.repeats, 0.0),
                        "default_video": bench_overhead_over_seeds(root, args.task, args.seeds, args.repeats, None),
                        "cpu_split": [recorder_cpu_split(args.task, 0, rate, root) for rate in (0.0, None)]}
            overhead["machine"]["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
            print(json.dumps(overhead, indent=2))
            return
        result = {
            "machine": {"cpus": os.cpu_count(), "load_average_1min_at_start": round(os.getloadavg()[0], 2)},
            "write": bench_write(root, TYPICAL, repeats),
            "trial_ls": bench_ls(root, 1_000 if args.quick else 10_000, repeats),
            "recording_overhead": bench_trial_overhead(root, 2 if args.quick else 5),
            "recording_overhead_without_video": bench_trial_overhead(root, 2 if args.quick else 5, video_rate_hz=0.0),
        }
    result["machine"]["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
