"""What Workspace.step emits: arm states and poses at 50 Hz, checkpoints at 5 Hz, events."""

import hashlib

import numpy as np
import pytest

from sufia.errors import UnknownName, UsageError
from sufia.records import ArmState, Event, ListSink, ObjectPoses, SimCheckpoint
from sufia.sim.psm import joint_names
from sufia.tasks.base import get_task


def test_state_and_checkpoint_rates_follow_simulated_time():
    task = get_task("needle_handover")
    with task.build(task.sample_scenario(1)) as ws:
        ws.sink = sink = ListSink()
        ws.step(1000)  # one second
        states = [r for r in sink.records if isinstance(r, ArmState)]
        poses = [r for r in sink.records if isinstance(r, ObjectPoses)]
        checkpoints = [r for r in sink.records if isinstance(r, SimCheckpoint)]
        assert len(states) == 2 * 50 and len(poses) == 50 and len(checkpoints) == 5
        assert {s.arm for s in states} == {"PSM1", "PSM2"}
        assert states[0].joint_names == joint_names("PSM1")
        assert np.diff([p.sim_time_s for p in poses]) == pytest.approx(np.full(49, 0.02))
        assert set(poses[-1].poses) == {"needle", "PSM1_tip", "PSM2_tip"}
        assert np.allclose(poses[-1].poses["PSM1_tip"][0], ws.tip_pose("PSM1").position)
        last = checkpoints[-1]
        assert last.sha256 == hashlib.sha256(last.state.tobytes()).hexdigest()
        assert last.step == 1000 and last.sim_time_s == pytest.approx(1.0)


def test_checkpoint_restores_the_exact_state():
    import mujoco

    task = get_task("needle_lift")
    with task.build(task.sample_scenario(1)) as ws:
        ws.controller.move_to("PSM1", (0.0, 0.0, 0.03))
        saved = ws.checkpoint()
        ws.step(300)
        after = ws.checkpoint()
        mujoco.mj_setState(ws.model, ws.data, saved.state, mujoco.mjtState.mjSTATE_INTEGRATION)
        ws.step(300)
        assert ws.checkpoint().sha256 == after.sha256


def test_bad_perturbations_and_names_are_clear_errors():
    task = get_task("needle_lift")
    with pytest.raises(UsageError, match="unknown kind 'explode'"):
        task.build(task.sample_scenario(0, perturbations=({"kind": "explode", "object": "needle"},)))
    with pytest.raises(UsageError, match="unknown object 'vessel'"):
        task.build(task.sample_scenario(0, perturbations=({"kind": "hide_object", "object": "vessel"},)))
    with pytest.raises(UsageError, match="offset"):
        task.build(task.sample_scenario(0, perturbations=({"kind": "move_object", "object": "needle", "offset": [1]},)))
    with task.build(task.sample_scenario(0)) as ws:
        with pytest.raises(UnknownName, match="PSM3"):
            ws.tip_pose("PSM3")
        with pytest.raises(UnknownName, match="shunt"):
            ws.object_pose("shunt")


def test_move_object_perturbation_fires_once_when_a_tip_comes_close():
    task = get_task("needle_lift")
    perturbation = {"kind": "move_object", "object": "needle", "trigger_distance": 0.02, "offset": [0.015, -0.01]}
    with task.build(task.sample_scenario(6, perturbations=(perturbation,))) as ws:
        ws.sink = sink = ListSink()
        start = ws.object_pose("needle").position
        ws.controller.move_to("PSM1", start + np.array([0.0, 0.0, 0.05]))
        assert np.allclose(ws.object_pose("needle").position, start, atol=1e-4)  # still > 20 mm away
        ws.controller.move_to("PSM1", start + np.array([0.0, 0.0, 0.012]))
        ws.controller.hold(0.2)
        moved = ws.object_pose("needle").position
        assert moved[:2] == pytest.approx(start[:2] + np.array([0.015, -0.01]), abs=5e-4)
        ws.controller.move_to("PSM1", moved + np.array([0.0, 0.0, 0.012]))
        ws.controller.hold(0.2)
        assert np.allclose(ws.object_pose("needle").position, moved, atol=5e-4)  # only once
        events = [r for r in sink.records if isinstance(r, Event) and r.event == "perturbation"]
        assert len(events) == 1 and events[0].detail["kind"] == "move_object"
        result = task.check(ws)
        assert not result.success


def test_expert_fails_when_the_needle_is_moved_away_under_it():
    task = get_task("needle_lift")
    perturbation = {"kind": "move_object", "object": "needle", "trigger_distance": 0.02, "offset": [0.02, 0.02]}
    with task.build(task.sample_scenario(6, perturbations=(perturbation,))) as ws:
        task.expert(ws)
        assert not task.check(ws).success
