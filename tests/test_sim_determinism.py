"""Same task, seed and commands: bitwise identical joint positions and object poses, also in a
fresh process."""

import hashlib
import json
import subprocess
import sys

from sufia.records import ArmState, ListSink, SimCheckpoint
from sufia.tasks.base import get_task

# Runs the same command sequence in any process and prints digests of everything recorded.
SCRIPT = r"""
import hashlib, json, sys
import sufia
from sufia.records import ArmState, ListSink, ObjectPoses, SimCheckpoint
from sufia.tasks.base import get_task

task = get_task(sys.argv[1])
with task.build(task.sample_scenario(int(sys.argv[2]), sys.argv[3])) as ws:
    ws.sink = sink = ListSink()
    task.expert(ws)
    joints, poses, states = hashlib.sha256(), hashlib.sha256(), hashlib.sha256()
    for r in sink.records:
        if isinstance(r, ArmState):
            joints.update(r.positions.tobytes()); joints.update(r.tip_position.tobytes())
        elif isinstance(r, ObjectPoses):
            for name in sorted(r.poses):
                poses.update(name.encode()); poses.update(r.poses[name][0].tobytes()); poses.update(r.poses[name][1].tobytes())
        elif isinstance(r, SimCheckpoint):
            states.update(r.state.tobytes())
    print(json.dumps({"joints": joints.hexdigest(), "poses": poses.hexdigest(), "states": states.hexdigest(),
                      "records": len(sink.records), "scene": ws.scene_sha256, "time": ws.sim_time}))
"""


def _run_fresh(task, seed, variant):
    out = subprocess.run([sys.executable, "-c", SCRIPT, task, str(seed), variant], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_expert_trajectory_is_bitwise_identical_across_processes():
    first = _run_fresh("needle_handover", 7, "N4")
    second = _run_fresh("needle_handover", 7, "N4")
    assert first == second
    assert first["records"] > 500


def test_in_process_run_matches_a_fresh_process():
    fresh = _run_fresh("needle_lift", 2, "N1")
    task = get_task("needle_lift")
    with task.build(task.sample_scenario(2, "N1")) as ws:
        ws.sink = sink = ListSink()
        task.expert(ws)
        joints = hashlib.sha256()
        for r in sink.records:
            if isinstance(r, ArmState):
                joints.update(r.positions.tobytes())
                joints.update(r.tip_position.tobytes())
        assert joints.hexdigest() == fresh["joints"]
        assert ws.scene_sha256 == fresh["scene"]


def test_different_seeds_give_different_scenes():
    task = get_task("needle_lift")
    a, b = task.sample_scenario(1), task.sample_scenario(2)
    assert a.params != b.params
    assert task.sample_scenario(1) == a
    with task.build(a) as wa, task.build(b) as wb:
        assert wa.scene_sha256 != wb.scene_sha256


class _RenderingSink(ListSink):
    """Renders a frame at every checkpoint, as a trial's perception calls would."""

    def __init__(self, workspace):
        super().__init__()
        self.workspace, self.frames = workspace, 0

    def emit(self, record):
        super().emit(record)
        if isinstance(record, SimCheckpoint):
            self.workspace.render()
            self.frames += 1


def test_rendering_between_steps_does_not_change_the_trajectory():
    fresh = _run_fresh("needle_lift", 2, "N1")
    task = get_task("needle_lift")
    with task.build(task.sample_scenario(2, "N1")) as ws:
        ws.sink = sink = _RenderingSink(ws)
        task.expert(ws)
        joints = hashlib.sha256()
        for r in sink.records:
            if isinstance(r, ArmState):
                joints.update(r.positions.tobytes())
                joints.update(r.tip_position.tobytes())
        assert sink.frames > 10
        assert joints.hexdigest() == fresh["joints"]
