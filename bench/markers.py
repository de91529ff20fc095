"""CPU of the 3D scene markers (store/markers.py) per real trial; prints one JSON document.

    python bench/markers.py [--tasks needle_lift] [--seeds 0 1 2] [--repeats 15]
                            [--against /work/main/store/markers.py]

Each trial runs once with recording on (no video) while the inputs of its markers are captured: the
compiled scene given to SceneMarkers.from_scene and every arm_state / message call, in order (log
times replaced by fixed ones, so ``messages_sha256`` compares across runs). The captured calls are
then replayed ``--repeats`` times on this thread's CPU clock: building the markers (from_scene) and
every state-rate MarkerArray, the first of which lays the array out. ``cold``: the module's
per-process caches of scene geometry and layouts emptied first (a scene new to the process);
``warm``: replayed again right after (the same scene recorded again, e.g. another model on the same
seed). ``--against`` imports another checkout's markers.py beside this one and alternates the two in
every repeat, so old and new are measured in the same run, and checks their messages are the same
bytes. ``in_trial_markers_ms``: the markers' CPU inside each recorded trial (``--trial-repeats`` per
module, alternated; the first is a scene new to the process, and the process's first trial also pays
rosbags' one-time serializer generation, ~40 ms): in a trial the caches of the CPU are cold between
state records, so it is more than a replay's. Figures are medians of this one run; the machine may be
shared.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import sufia  # noqa: F401  (selects the EGL renderer)
from sufia.runner import TrialSpec, run_trial
from sufia.store import markers as markers_module
from sufia.store import viewer
from sufia.store.store import Store

_EPOCH_NS = 1_800_000_000 * 10**9


def capture(module: ModuleType, task: str, seed: int, root: Path) -> tuple[tuple, list[tuple], float]:
    """One trial recorded with ``module``'s SceneMarkers drawing the markers: the from_scene arguments, the
    arm_state / message calls, and the thread CPU seconds those calls took inside the trial (the module's
    caches as this process left them: cold for a scene new to it)."""
    scenes: list[tuple] = []
    calls: list[tuple] = []
    spent = [0.0]

    def timed(method: Any, *args: Any) -> Any:
        c0 = time.thread_time()
        try:
            return method(*args)
        finally:
            spent[0] += time.thread_time() - c0

    class Capturing(module.SceneMarkers):  # type: ignore[name-defined, misc]
        @classmethod
        def from_scene(cls, model, attachments):
            scenes.append((model, dict(attachments)))
            return timed(super().from_scene, model, attachments)

        def arm_state(self, *args):
            calls.append(("arm", args))
            return timed(super().arm_state, *args)

        def message(self, log_time_ns, poses):
            # log times are wall clock: replayed at a fixed 50 Hz from a fixed epoch, so digests compare across runs
            calls.append(("message", (_EPOCH_NS + 20_000_000 * len(calls), poses)))
            return timed(super().message, log_time_ns, poses)

    installed = viewer.SceneMarkers
    viewer.SceneMarkers = Capturing  # type: ignore[misc]
    try:
        store = Store.open(root / f"{task}-{seed}-{len(list(root.iterdir()))}", create=True)
        run_trial(TrialSpec(task=task, seed=seed, video_rate_hz=0.0), store)
        store.close()
    finally:
        viewer.SceneMarkers = installed  # type: ignore[misc]
    if len(scenes) != 1:
        raise RuntimeError(f"{task} seed {seed}: {len(scenes)} scenes drawn, expected 1")
    return scenes[0], calls, spent[0]


def replay(module: ModuleType, scene: tuple, calls: list[tuple]) -> tuple[dict[str, float], list[bytes]]:
    """Thread CPU seconds of one trial's markers from ``module``: building them (from_scene), the calls
    up to the first message (which lays the MarkerArray out) and all calls; and the messages."""
    c0 = time.thread_time()
    markers = module.SceneMarkers.from_scene(*scene)
    c1 = time.thread_time()
    out = []
    first = None
    for kind, args in calls:
        if kind == "arm":
            markers.arm_state(*args)
        else:
            out.append(markers.message(*args))
            if first is None:
                first = time.thread_time() - c1
    c2 = time.thread_time()
    return {"build": c1 - c0, "first_message": first or 0.0, "messages": c2 - c1, "trial": c2 - c0}, out


def clear_caches(module: ModuleType) -> None:
    """Empty the module's per-process caches of scene geometry and layouts (where it has them)."""
    for name in ("_GEOMETRIES", "_LAYOUTS"):
        cache = getattr(module, name, None)
        if cache is not None:
            cache.clear()


def load_module(path: str) -> ModuleType:
    """Another checkout's store/markers.py, imported beside this one (it imports sufia.store.codecs from here)."""
    spec = importlib.util.spec_from_file_location("markers_against", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def figures(runs: list[dict[str, float]], count: int) -> dict[str, float]:
    median = {key: statistics.median(run[key] for run in runs) for key in runs[0]}
    return {"build_ms": round(median["build"] * 1e3, 3), "first_message_ms": round(median["first_message"] * 1e3, 3),
            "messages_ms": round(median["messages"] * 1e3, 3), "trial_ms": round(median["trial"] * 1e3, 3),
            "trial_ms_min": round(min(run["trial"] for run in runs) * 1e3, 3),
            "us_per_message": round(median["messages"] / max(count, 1) * 1e6, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="*", default=["needle_lift"])
    parser.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--trial-repeats", type=int, default=3,
                        help="recorded trials per module per seed (the markers' CPU inside them is reported)")
    parser.add_argument("--against", default=None,
                        help="another checkout's store/markers.py, replayed alternately with this one in this run")
    args = parser.parse_args()
    modules = {"this": markers_module}
    if args.against:
        modules["against"] = load_module(args.against)
    load = round(os.getloadavg()[0], 2)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks:
            for seed in args.seeds:
                in_trial: dict[str, list[float]] = {name: [] for name in modules}
                for repeat in range(args.trial_repeats):  # recorded trials, each module in turn
                    for name in list(modules) if repeat % 2 == 0 else list(modules)[::-1]:
                        scene, calls, spent = capture(modules[name], task, seed, Path(tmp))
                        in_trial[name].append(spent)
                count = sum(kind == "message" for kind, _args in calls)
                cold: dict[str, list] = {name: [] for name in modules}
                warm: dict[str, list] = {name: [] for name in modules}
                out: dict[str, list[bytes]] = {}
                for repeat in range(args.repeats):
                    order = list(modules) if repeat % 2 == 0 else list(modules)[::-1]  # alternate who goes first
                    for name in order:
                        clear_caches(modules[name])
                        run, out[name] = replay(modules[name], scene, calls)
                        cold[name].append(run)
                        warm[name].append(replay(modules[name], scene, calls)[0])
                row = {"task": task, "seed": seed, "messages": count,
                       "in_trial_markers_ms": {name: [round(spent * 1e3, 3) for spent in in_trial[name]]
                                               for name in modules},
                       "messages_sha256": hashlib.sha256(b"".join(out["this"])).hexdigest()}
                if "against" in modules:
                    row["messages_equal_to_against"] = out["this"] == out["against"]
                for name in modules:
                    row[name] = {"cold": figures(cold[name], count), "warm": figures(warm[name], count)}
                rows.append(row)
    print(json.dumps({"benchmark": "markers", "this": markers_module.__file__, "against": args.against,
                      "python": sys.executable, "load_average_1min_at_start": load,
                      "load_average_1min_at_end": round(os.getloadavg()[0], 2), "repeats": args.repeats,
                      "trials": rows}, indent=2))


if __name__ == "__main__":
    main()
