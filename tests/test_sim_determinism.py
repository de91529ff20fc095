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


def test_the_jaw_sums_are_numpys_bit_for_bit():
    """Workspace.numpy_sum (a jaw's two joints, summed in Python for the 50 Hz arm states) gives
    float(np.sum(pair)) bit for bit: signed zeros, subnormals, infinities, NaN and random pairs."""
    import itertools
    import struct
    import warnings

    import numpy as np

    from sufia.sim.workspace import numpy_sum

    special = [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e-300, -1e-300, 0.1, 3.5, 1e308, -1e308,
               float("inf"), float("-inf"), float("nan")]
    rng = np.random.default_rng(0)
    random_pairs = (rng.standard_normal((20000, 2)) * 10.0 ** rng.integers(-30, 30, (20000, 2))).tolist()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpy warns on inf - inf
        for pair in [list(p) for p in itertools.product(special, repeat=2)] + random_pairs:
            expected, got = float(np.sum(np.array(pair))), numpy_sum(pair)
            assert struct.pack("<d", got) == struct.pack("<d", expected) or (got != got and expected != expected), pair
        for values in ([], [1.5], [0.1, 0.2, 0.3], [1e-3] * 9):  # other lengths go to numpy
            assert numpy_sum(values) == float(np.sum(np.array(values, dtype=float)))
