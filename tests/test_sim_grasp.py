"""Weld grasping: engages only with both jaws on the needle, holds it rigidly, releases on open."""

import numpy as np
import pytest

from sufia.records import Event, ListSink
from sufia.tasks.base import get_task
from sufia.tasks.needle_scene import GRASP_DEPTH, NEEDLE, grasp_target, needle_lowest_point
from sufia.tasks.needles import needle_spec


def _lift_workspace(seed=4, variant="N1", perturbations=()):
    task = get_task("needle_lift")
    return task.build(task.sample_scenario(seed, variant, perturbations))


def _needle_in_jaw(ws):
    tip, rotation = ws.tip_pose("PSM1").position, ws.tip_rotation("PSM1")
    return rotation.T @ (ws.object_pose(NEEDLE).position - tip)


def _descend(ws, dx=0.0, dy=0.0, dz=0.0):
    point, yaw = grasp_target(ws, needle_spec(ws.scenario.variant), 0.5)
    c = ws.controller
    c.move_to("PSM1", (point[0] + dx, point[1] + dy, point[2] + 0.02), yaw)
    c.move_to("PSM1", (point[0] + dx, point[1] + dy, point[2] - GRASP_DEPTH + dz))
    return point


def test_grasped_needle_stays_within_a_millimetre_while_lifted_and_carried():
    with _lift_workspace() as ws:
        ws.sink = sink = ListSink()
        point = _descend(ws)
        ws.controller.close_jaw("PSM1")
        assert ws.grasped_object("PSM1") == NEEDLE
        in_jaw = _needle_in_jaw(ws)
        start = ws.object_pose(NEEDLE).position
        ws.controller.move_to("PSM1", (point[0], point[1], point[2] + 0.02))
        lifted = _needle_in_jaw(ws)
        ws.controller.move_to("PSM1", (point[0] + 0.03, point[1], point[2] + 0.02))
        ws.controller.hold(0.3)
        carried = _needle_in_jaw(ws)
        assert np.linalg.norm(lifted - in_jaw) < 1e-3
        assert np.linalg.norm(carried - in_jaw) < 1e-3
        moved = ws.object_pose(NEEDLE).position - start
        assert moved[2] == pytest.approx(0.02, abs=1e-3) and moved[0] == pytest.approx(0.03, abs=1e-3)
        grasps = [r for r in sink.records if isinstance(r, Event) and r.event == "grasp"]
        assert [(g.detail["arm"], g.detail["object"]) for g in grasps] == [("PSM1", NEEDLE)]


def _circle_centre_offset(ws):
    # N1 is a semicircle of radius 15 mm whose bounding-box centre is 7.5 mm from the circle
    # centre; no part of the wire is within 15 mm of the circle centre.
    point, _ = grasp_target(ws, needle_spec("N1"), 0.5)
    centre = ws.object_pose(NEEDLE).position + ws.object_rotation(NEEDLE) @ np.array([-0.0075, 0.0, 0.0])
    return (centre[0] - point[0], centre[1] - point[1], 0.0)


@pytest.mark.parametrize("where", ["above", "beside"])
def test_closing_without_both_jaws_on_the_needle_grasps_nothing(where):
    with _lift_workspace() as ws:
        offset = (0.0, 0.0, 0.006) if where == "above" else _circle_centre_offset(ws)
        point = _descend(ws, *offset)
        ws.controller.close_jaw("PSM1")
        assert ws.grasped_object("PSM1") is None
        ws.controller.move_to("PSM1", (point[0], point[1], point[2] + 0.03))
        assert needle_lowest_point(ws, needle_spec("N1")) < 0.005


def test_opening_the_jaw_releases_and_the_needle_falls():
    with _lift_workspace() as ws:
        ws.sink = sink = ListSink()
        point = _descend(ws)
        ws.controller.close_jaw("PSM1")
        ws.controller.move_to("PSM1", (point[0], point[1], point[2] + 0.03))
        ws.controller.open_jaw("PSM1")
        ws.controller.hold(0.5)
        assert ws.grasped_object("PSM1") is None
        assert needle_lowest_point(ws, needle_spec("N1")) < 0.006
        assert [r.event for r in sink.records if isinstance(r, Event)] == ["grasp", "release"]


def test_grasp_slip_perturbation_drops_the_needle():
    with _lift_workspace(perturbations=({"kind": "grasp_slip", "object": "needle", "after_s": 0.3},)) as ws:
        ws.sink = sink = ListSink()
        point = _descend(ws)
        ws.controller.close_jaw("PSM1")
        ws.controller.move_to("PSM1", (point[0], point[1], point[2] + 0.03))
        ws.controller.hold(0.5)
        assert ws.grasped_object("PSM1") is None
        assert needle_lowest_point(ws, needle_spec("N1")) < 0.006
        events = [r for r in sink.records if isinstance(r, Event)]
        assert [e.event for e in events] == ["grasp", "perturbation", "release"]
        assert events[1].sim_time_s - events[0].sim_time_s == pytest.approx(0.3, abs=0.002)


@pytest.mark.parametrize("perturbations", [(), ({"kind": "grasp_slip", "object": NEEDLE, "after_s": 0.2},)],
                         ids=["held", "slip-perturbation"])
def test_steps_taken_together_give_the_states_of_steps_taken_one_by_one(perturbations):
    """Workspace.step hands runs of idle steps to one mj_step(nstep) call (GraspManager.idle_updates).
    Stepped one by one instead, a grasp, lift, carry and release must give the same states and records
    bit for bit, and every update() that idle_updates() called idle must change nothing."""
    import pickle

    from sufia.sim.grasp import GraspManager

    def run(one_by_one: bool):
        with _lift_workspace(perturbations=perturbations) as ws:
            ws.sink = sink = ListSink()
            idle_checked = [0]
            if one_by_one:
                grasp, update = ws.grasp, ws.grasp.update
                grasp.idle_updates = lambda: 0  # every step through update() and a single mj_step

                def checked_update(data, sim_time):
                    idle = GraspManager.idle_updates(grasp)
                    before = pickle.dumps(grasp.grips)
                    changes = update(data, sim_time)
                    if idle:
                        assert changes == [] and pickle.dumps(grasp.grips) == before
                        idle_checked[0] += 1
                    return changes

                grasp.update = checked_update
            point = _descend(ws)
            ws.controller.close_jaw("PSM1")
            ws.controller.move_to("PSM1", (point[0], point[1], point[2] + 0.02))
            ws.controller.move_to("PSM1", (point[0] + 0.02, point[1], point[2] + 0.02))
            ws.controller.open_jaw("PSM1")
            ws.controller.hold(0.1)
            state = b"".join(np.ascontiguousarray(a).tobytes() for a in (ws.data.qpos, ws.data.qvel, ws.data.act))
            records = [(type(r).__name__, getattr(r, "sim_time_s", None), getattr(r, "sha256", None),
                        getattr(r, "event", None)) for r in sink.records]
            return state, records, ws.step_count, idle_checked[0]

    batched, one_by_one = run(False), run(True)
    assert one_by_one[3] > 1000  # the idle claim was checked on many steps
    assert batched[:3] == one_by_one[:3]
