"""A trial against its physical floor, and batch throughput with where the time goes: prints JSON.

Floor of a trial = its simulated steps / the raw ``mj_step`` rate on the same scene (arms holding
still, nothing else running) + its camera frames x the cost of one RGB+depth+segmentation frame
(+ video previews x the cost of one preview), each measured on the seed's own scene just before its
trials. The trial is a reference (scripted) trial with
recording on, run in this one process after a warm-up; wall time covers all of ``run_trial``
(scene build, planning, physics, rendering, perception, recording). Median over seeds. The wall
time against the floor comes from uninstrumented trials; the split from a second, timed run of
each seed (its own wall time is reported as instrumented_wall_s_median). cpu_over_cpu_floor is the
same ratio in CPU seconds of the process (all GL threads), steadier when other work shares the cores.
The raw mj_step rate comes from the idle scene (arms still); *_trial_states gives the floor again with
mj_step timed from each of the trial's own checkpoints to the next (its contacts and welds), which is
the physics no implementation of that trial can skip.

The split (exclusive seconds per trial, nested timers subtract their children; floor_parts_s_median
gives the floor's physics and render parts for the same trials, split_over_floor_parts the ratios): physics (mj_step,
also the nstep calls that take several steps at once),
sim_loop (Workspace.step around it: grasp rule, perturbations, building state records), render
(perception frames and video previews), ik_planning (straight-line move planning), perception
(detect_object less its render), recording (the recorder's emit/write/finish), robot_api (the API
calls the planner code makes, less all of the above), llm_sandbox (the planner backend and the
code worker less the API calls), other (scene build, the loop, everything else).

Batch throughput: a real ``sufia trial run --trials N`` process, trials per CPU-second (user+sys of
the process and its children); start-up is the CPU of a ``--trials 1`` process less one trial's.

    python bench/floor.py [--quick] [--tasks needle_lift ...] [--seeds 5] [--batch 20]

The machine is shared: quote medians and ratios from one run, and say how loaded it was.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import mujoco

import sufia  # noqa: F401  (selects the EGL renderer)
from sufia.tasks.base import get_task, task_names

CATEGORIES = ("physics", "sim_loop", "render", "ik_planning", "perception", "recording", "robot_api", "llm_sandbox")


class Split:
    """Exclusive wall time per category: a timed call nested in another is taken out of its parent."""

    def __init__(self) -> None:
        self.totals = dict.fromkeys(CATEGORIES, 0.0)
        self._stack: list[list[float]] = []  # [start, time spent in timed children]

    def wrap(self, owner, name: str, category: str, stack: ExitStack) -> None:
        original = getattr(owner, name)
        split = self

        def timed(*args, **kwargs):
            split._stack.append([time.perf_counter(), 0.0])
            try:
                return original(*args, **kwargs)
            finally:
                started, children = split._stack.pop()
                spent = time.perf_counter() - started
                split.totals[category] += spent - children
                if split._stack:
                    split._stack[-1][1] += spent

        setattr(owner, name, timed)
        stack.callback(setattr, owner, name, original)


def instrument(split: Split, stack: ExitStack) -> None:
    from sufia.planner import api, loop, sandbox_process
    from sufia.planner.reference import ReferencePlanner
    from sufia.sim import camera, controller, workspace
    from sufia.store import recorder

    split.wrap(workspace.mujoco, "mj_step", "physics", stack)  # the module workspace steps through
    split.wrap(workspace.Workspace, "step", "sim_loop", stack)
    split.wrap(sandbox_process.CodeWorker, "_answer", "robot_api", stack)
    split.wrap(camera.Endoscope, "render", "render", stack)
    split.wrap(camera.Endoscope, "preview_rgb", "render", stack)
    split.wrap(controller.Controller, "_plan_segment", "ik_planning", stack)
    split.wrap(api.RobotAPI, "detect_object", "perception", stack)
    for method in ("emit", "write_video_frame", "finish"):
        split.wrap(recorder.TrialRecorder, method, "recording", stack)
    split.wrap(ReferencePlanner, "complete", "llm_sandbox", stack)
    split.wrap(sandbox_process.CodeWorker, "run", "llm_sandbox", stack)
    split.wrap(sandbox_process.InProcessCode, "run", "llm_sandbox", stack)
    del loop  # imported so the planner's modules are loaded before timing starts


def counted(workspace) -> dict[str, int]:
    """Count the frames a workspace renders (instance attributes shadow its methods)."""
    counts = {"frames": 0, "previews": 0}
    render, preview = workspace.render, workspace.render_preview

    def render_counted():
        counts["frames"] += 1
        return render()

    def preview_counted(size):
        counts["previews"] += 1
        return preview(size)

    workspace.render, workspace.render_preview = render_counted, preview_counted
    return counts


def raw_step_rate(task, seed: int, steps: int) -> tuple[float, float]:
    """Raw mj_step rate per wall second and per CPU second."""
    with task.build(task.sample_scenario(seed)) as ws:
        model, data = ws.model, ws.data
        for _ in range(50):
            mujoco.mj_step(model, data)
        started, cpu_started = time.perf_counter(), time.process_time()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        return steps / (time.perf_counter() - started), steps / (time.process_time() - cpu_started)


class Checkpoints:
    """An extra sink keeping the trial's checkpoint states (its simulated states at 5 Hz)."""

    def __init__(self) -> None:
        self.states: list = []

    def emit(self, record) -> None:
        from sufia.records import SimCheckpoint

        if isinstance(record, SimCheckpoint):
            self.states.append(record.state)


def trial_state_step_rate(workspace, states: list) -> tuple[float, int]:
    """Raw mj_step rate per wall second over the states the trial itself went through: from each
    checkpoint (controls included), the steps to the next one, with nothing but mj_step. Contacts and
    active welds make these steps dearer than those of the idle scene raw_step_rate times. After the
    trial, so a weld's relative pose is the last one its grasp set (one grasp per arm and object here)."""
    model, data = workspace.model, workspace.data
    every = max(1, round(1.0 / (workspace.checkpoint_rate_hz * model.opt.timestep)))
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    steps, spent = 0, 0.0
    for state in states:
        mujoco.mj_setState(model, data, state, spec)
        started = time.perf_counter()
        for _ in range(every):
            mujoco.mj_step(model, data)
        spent += time.perf_counter() - started
        steps += every
    return (steps / spent if spent else 0.0), steps


def frame_costs(task, seed: int, video_size: int | None, repeats: int = 5) -> tuple[float, float, float]:
    """Wall seconds of a frame and of a preview, and CPU seconds of a frame (all GL threads)."""
    with task.build(task.sample_scenario(seed)) as ws:
        ws.render()  # the first frame creates the GL context
        full, full_cpu = [], []
        for _ in range(repeats):
            started, cpu_started = time.perf_counter(), time.process_time()
            ws.render()
            full.append(time.perf_counter() - started)
            full_cpu.append(time.process_time() - cpu_started)
        preview = []
        if video_size:
            ws.render_preview(video_size)
            for _ in range(repeats):
                started = time.perf_counter()
                ws.render_preview(video_size)
                preview.append(time.perf_counter() - started)
        return statistics.median(full), statistics.median(preview) if preview else 0.0, statistics.median(full_cpu)


def one_trial(name: str, seed: int, store, video_rate_hz: float | None, instrumented: bool) -> dict:
    """One trial's wall and CPU time; ``instrumented``: also its split (the timers slow the trial down,
    by ~2 us a timed call, so the wall time quoted against the floor comes from an uninstrumented run)."""
    from sufia.runner import TrialSpec, build_trial, run_trial

    spec = TrialSpec(task=name, seed=seed) if video_rate_hz is None else TrialSpec(task=name, seed=seed,
                                                                                   video_rate_hz=video_rate_hz)
    split = Split()
    checkpoints = Checkpoints() if instrumented else None
    started, cpu_started = time.perf_counter(), time.process_time()
    workspace = build_trial(spec, None, None)[2]  # the scene run_trial would build, so frames can be counted
    counts = counted(workspace)
    with ExitStack() as stack:
        if instrumented:
            instrument(split, stack)
        summary = run_trial(spec, store, workspace=workspace, extra_sink=checkpoints)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    trial = {"wall_s": wall, "cpu_s": cpu, "steps": workspace.step_count, "outcome": summary.outcome, **counts,
             "split_s": split.totals, "video_rate_hz": spec.video_rate_hz}
    if checkpoints is not None:
        trial["trial_state_step_rate"] = trial_state_step_rate(workspace, checkpoints.states)[0]
    return trial


def bench_task(name: str, seeds: int, store, video_rate_hz: float | None) -> dict:
    from sufia.runner import TrialSpec
    from sufia.store.video import VIDEO_SIZE

    task = get_task(name)
    video = (TrialSpec(task=name, seed=0).video_rate_hz if video_rate_hz is None else video_rate_hz) > 0
    one_trial(name, 0, store, video_rate_hz, instrumented=False)  # warm-up: imports, GL, sandbox server
    trials, timed = [], []
    for seed in range(seeds):
        # Each seed's floor on its own scene, measured next to its trials (the load drifts over a run),
        # then the trial and its timed run one after the other, so both see about the same load.
        rate, cpu_rate = raw_step_rate(task, seed, 2000)
        frame_s, preview_s, frame_cpu_s = frame_costs(task, seed, VIDEO_SIZE if video else None)
        costs = {"rate": rate, "cpu_rate": cpu_rate, "frame_s": frame_s, "preview_s": preview_s, "frame_cpu_s": frame_cpu_s}
        trials.append({**one_trial(name, seed, store, video_rate_hz, instrumented=False), **costs})
        timed.append({**one_trial(name, seed, store, video_rate_hz, instrumented=True), **costs})

    def render_floor(t: dict) -> float:
        return t["frames"] * t["frame_s"] + t["previews"] * t["preview_s"]

    def median(values) -> float:
        return statistics.median(list(values))

    floors = [t["steps"] / t["rate"] + render_floor(t) for t in trials]
    # The same in CPU seconds (previews left out): steadier than wall time on a loaded machine.
    cpu_floors = [t["steps"] / t["cpu_rate"] + t["frames"] * t["frame_cpu_s"] for t in trials]
    # The same floor with mj_step timed on the trial's own states (per seed, from its timed run).
    state_floors = [t["steps"] / s["trial_state_step_rate"] + render_floor(t) for t, s in zip(trials, timed, strict=True)]
    split = {c: round(median(t["split_s"][c] for t in timed), 4) for c in CATEGORIES}
    split["other"] = round(median(t["wall_s"] - sum(t["split_s"].values()) for t in timed), 4)
    # The floor's two parts next to the split's physics and render of the same (timed) trials: what a
    # trial spends on them beyond the floor (contacts slow mj_step; first frames of a scene, ...).
    floor_parts = {"physics": median(t["steps"] / t["rate"] for t in timed),
                   "physics_trial_states": median(t["steps"] / t["trial_state_step_rate"] for t in timed),
                   "render": median(render_floor(t) for t in timed)}
    return {
        "seeds": seeds,
        "outcomes": [t["outcome"] for t in trials],
        "wall_s_median": round(median(t["wall_s"] for t in trials), 4),
        "cpu_s_median": round(median(t["cpu_s"] for t in trials), 4),  # all threads (llvmpipe renders on several)
        "instrumented_wall_s_median": round(median(t["wall_s"] for t in timed), 4),
        "floor_s_median": round(median(floors), 4),
        "wall_over_floor_median": round(median(t["wall_s"] / f for t, f in zip(trials, floors, strict=True)), 3),
        "target_wall_over_floor": 1.3,
        "cpu_over_cpu_floor_median": round(median(t["cpu_s"] / f for t, f in zip(trials, cpu_floors, strict=True)), 3),
        "steps_median": median(t["steps"] for t in trials),
        "frames": trials[0]["frames"], "video_previews": trials[0]["previews"],
        "raw_mj_step_per_s_median": round(median(t["rate"] for t in trials)),
        "trial_states_mj_step_per_s_median": round(median(t["trial_state_step_rate"] for t in timed)),
        "floor_trial_states_s_median": round(median(state_floors), 4),
        "wall_over_floor_trial_states_median": round(median(
            t["wall_s"] / f for t, f in zip(trials, state_floors, strict=True)), 3),
        "frame_ms_median": round(median(t["frame_s"] for t in trials) * 1e3, 2),
        "preview_ms_median": round(median(t["preview_s"] for t in trials) * 1e3, 2),
        "split_s_median": split,
        "floor_parts_s_median": {k: round(v, 4) for k, v in floor_parts.items()},
        "split_over_floor_parts": {k: round(split[k.split("_")[0]] / v, 3) if v else None for k, v in floor_parts.items()},
    }


def cpu_of(command: list[str], env: dict) -> tuple[float, float]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def bench_batch(root: Path, trials: int) -> dict:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    run = [sys.executable, "-m", "sufia.cli", "trial", "run", "--task", "needle_lift", "--format", "json"]
    wall_one, cpu_one = cpu_of(run + ["--trials", "1", "--store", str(root / "batch1")], env)
    wall_n, cpu_n = cpu_of(run + ["--trials", str(trials), "--store", str(root / "batchN")], env)
    per_trial = (cpu_n - cpu_one) / (trials - 1)
    return {"trials": trials, "wall_s": round(wall_n, 2), "cpu_s": round(cpu_n, 2),
            "trials_per_cpu_s": round(trials / cpu_n, 3), "cpu_s_per_trial_marginal": round(per_trial, 3),
            "startup_cpu_s": round(cpu_one - per_trial, 3), "one_trial_process_wall_s": round(wall_one, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="needle_lift only, 3 seeds, a batch of 4")
    parser.add_argument("--tasks", nargs="*", default=None)
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--batch", type=int, default=None)
    parser.add_argument("--video-rate", type=float, default=None, help="default: the recording default")
    args = parser.parse_args()
    tasks = args.tasks or (["needle_lift"] if args.quick else task_names())
    seeds = args.seeds or (3 if args.quick else 5)
    batch = args.batch or (4 if args.quick else 20)
    from sufia.store.store import Store

    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        store = Store.open(root / "store", create=True)
        report = {"benchmark": "floor", "mujoco": mujoco.__version__, "cpu_count": os.cpu_count(),
                  "tasks": {name: bench_task(name, seeds, store, args.video_rate) for name in tasks}}
        store.close()
        report["batch"] = bench_batch(root, batch) if batch > 1 else None
    report["load_average_1min"] = {"start": round(load_start, 2), "end": round(os.getloadavg()[0], 2)}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
