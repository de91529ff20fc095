"""What the endoscope video stream costs a trial, by frame rate; prints one JSON document.

    python bench/video.py [--quick] [--rates 0 1 2 4] [--repeats 7]

The same reference needle-lift trial (seed 0) runs with recording off (bench/record.py's
NullStore) and with recording on at each video rate, interleaved in every round so that the
machine's load drifts over all of them alike; each figure is the median over the rounds of this
one run, as a ratio to recording off (the overhead bench/record.py reports for the default rate).
Because whole-trial ratios on a loaded machine move by more than the video costs, the seconds each
trial spends on its video frames are also timed inside it (VideoTimer): video_share_of_off is
that time over the recording-off trial, the video's own addition to the overhead ratio, and
video_cpu_share_of_off the process CPU spent there (the CPU GL's rasterizer threads included) over
the recording-off trial's CPU, which a loaded machine moves far less than wall time.
The CPU-time ratio (this process, whose threads include the CPU GL's rasterizer) is given beside
it: it moves far less with other jobs on the machine than wall time. It also gives each rate's file size and frame count, and the cost of one preview frame and its
JPEG in a warm workspace. The machine is shared: quote figures from one run with its load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from record import NullStore

import sufia  # noqa: F401  (selects the EGL renderer)
from sufia.runner import TrialSpec, run_trial
from sufia.store.store import Store
from sufia.store.video import DEFAULT_VIDEO_RATE_HZ, VIDEO_SIZE, encode_jpeg
from sufia.tasks.base import get_task


def median_ms(values: list[float]) -> float:
    return round(statistics.median(values) * 1e3, 2)


def frame_cost(repeats: int = 15) -> dict:
    task = get_task("needle_lift")
    with task.build(task.sample_scenario(0)) as ws:
        ws.render()  # the perception renderer the previews share
        ws.render_preview(VIDEO_SIZE)
        render, render_cpu, encode = [], [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            rgb = ws.render_preview(VIDEO_SIZE)
            t1, c1 = time.perf_counter(), time.process_time()
            jpeg = encode_jpeg(rgb)
            encode.append(time.perf_counter() - t1)
            render.append(t1 - t0)
            render_cpu.append(c1 - c0)  # this process's CPU: the CPU GL's rasterizer threads included
    return {"size": VIDEO_SIZE, "render_ms_median": median_ms(render), "render_cpu_ms_median": median_ms(render_cpu),
            "jpeg_ms_median": median_ms(encode), "jpeg_bytes": len(jpeg)}


class VideoTimer:
    """Seconds (wall, and this process's CPU) a trial spends writing video frames (VideoTap.write_frame),
    less the perception renderer's acquisition that the first frame makes early (perception would make it anyway)."""

    def __init__(self) -> None:
        from sufia.sim import renderers
        from sufia.video import VideoTap

        self.seconds, self._acquired, self._inside = 0.0, 0.0, False
        self.cpu_seconds, self._acquired_cpu = 0.0, 0.0
        write, acquire = VideoTap.write_frame, renderers.acquire
        timer = self

        def timed_write(tap, sim_time_s):
            timer._inside, t0, c0 = True, time.perf_counter(), time.process_time()
            try:
                write(tap, sim_time_s)
            finally:
                timer._inside = False
                timer.seconds += time.perf_counter() - t0
                timer.cpu_seconds += time.process_time() - c0

        def timed_acquire(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return acquire(*args, **kwargs)
            finally:
                if timer._inside:
                    timer._acquired += time.perf_counter() - t0
                    timer._acquired_cpu += time.process_time() - c0

        VideoTap.write_frame, renderers.acquire = timed_write, timed_acquire

    def take(self) -> tuple[float, float]:
        """(wall seconds, CPU seconds) since the last take."""
        seconds, cpu = self.seconds - self._acquired, self.cpu_seconds - self._acquired_cpu
        self.seconds = self._acquired = self.cpu_seconds = self._acquired_cpu = 0.0
        return seconds, cpu


def overhead_by_rate(root: Path, rates: list[float], rounds: int, task: str = "needle_lift", seed: int = 0) -> dict:
    stores = {rate: Store.open(root / f"rate-{rate}", create=True) for rate in rates}
    specs = {rate: TrialSpec(task=task, seed=seed, video_rate_hz=rate) for rate in rates}
    run_trial(specs[rates[0]], NullStore())  # warm-up: imports, GL context, sandbox server
    for rate in rates:
        run_trial(specs[rate], stores[rate])
    off, on = [], {rate: [] for rate in rates}
    off_cpu, on_cpu = [], {rate: [] for rate in rates}
    video_s: dict[float, list[float]] = {rate: [] for rate in rates}
    video_cpu_s: dict[float, list[float]] = {rate: [] for rate in rates}
    timer = VideoTimer()

    def timed(spec, store, walls, cpus):
        t0, c0 = time.perf_counter(), time.process_time()
        run_trial(spec, store)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)

    for _ in range(rounds):
        timed(specs[rates[0]], NullStore(), off, off_cpu)
        for rate in rates:
            timer.take()
            timed(specs[rate], stores[rate], on[rate], on_cpu[rate])
            seconds, cpu = timer.take()
            video_s[rate].append(seconds)
            video_cpu_s[rate].append(cpu)
    out = {"off_s_median": round(statistics.median(off), 3), "off_cpu_s_median": round(statistics.median(off_cpu), 3),
           "rounds": rounds, "task": task, "seed": seed, "rates": {}}
    for rate in rates:
        recorded = stores[rate].trials()[-1]
        path = stores[rate].path / recorded.file
        out["rates"][str(rate)] = {
            "on_s_median": round(statistics.median(on[rate]), 3),
            "ratio": round(statistics.median(on[rate]) / statistics.median(off), 3),
            "ratio_of_fastest": round(min(on[rate]) / min(off), 3),
            # this process's CPU (the GL rasterizer's threads included), less sensitive to other load than wall time
            "cpu_ratio": round(statistics.median(on_cpu[rate]) / statistics.median(off_cpu), 3),
            # the video's own share, timed inside the same trials: its overhead on top of recording without video
            "video_s_median": round(statistics.median(video_s[rate]), 4),
            "video_share_of_off": round(statistics.median(video_s[rate]) / statistics.median(off), 4),
            "video_cpu_s_median": round(statistics.median(video_cpu_s[rate]), 4),
            "video_cpu_share_of_off": round(statistics.median(video_cpu_s[rate]) / statistics.median(off_cpu), 4),
            "file_MB": round(path.stat().st_size / 1e6, 3), "sim_time_s": recorded.sim_time_s,
            "frames": video_frames(path)}
        stores[rate].close()
    return out


def video_frames(path: Path) -> int:
    from mcap.reader import make_reader

    from sufia.store.video import VIDEO_TOPIC

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    ids = [c.id for c in summary.channels.values() if c.topic == VIDEO_TOPIC]
    return sum(summary.statistics.channel_message_counts.get(i, 0) for i in ids)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 rounds")
    parser.add_argument("--rates", type=float, nargs="+", default=[0.0, 1.0, 2.0, 4.0])
    parser.add_argument("--repeats", type=int, default=7, help="rounds (each runs every rate once)")
    args = parser.parse_args()
    result = {"machine": {"cpus": os.cpu_count(), "load_average_1min_at_start": round(os.getloadavg()[0], 2)},
              "default_video_rate_hz": DEFAULT_VIDEO_RATE_HZ, "frame": frame_cost()}
    with tempfile.TemporaryDirectory() as tmp:
        result["overhead"] = overhead_by_rate(Path(tmp), args.rates, 3 if args.quick else args.repeats)
    result["machine"]["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
