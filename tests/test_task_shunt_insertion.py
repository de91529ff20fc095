"""shunt_insertion in the full simulated workspace: the expert through the controller, the checker on real end states."""

from __future__ import annotations

import math

import pytest
from tasks2_helpers import trajectory_digest

from sufia.sim.tubes import LIFT_HEIGHT, ShuntState
from sufia.tasks.base import get_task, task_names
from sufia.tasks.shunt_insertion import ARM, MIN_LENGTH_INSIDE, yaw_of

TASK = "shunt_insertion"
SEEDS = range(10)


@pytest.fixture(scope="module")
def task():
    return get_task(TASK)


def test_registered_with_the_papers_instruction(task):
    assert TASK in task_names()
    assert task.arms == ("PSM1",)
    assert task.instruction.startswith("Lift the small shunt from the middle")
    assert "Only lift the tube by 8 millimeters" in task.instruction
    assert "8 mm" in task.success_criteria


def test_scenario_is_a_function_of_the_seed(task):
    a, b, c = task.sample_scenario(3), task.sample_scenario(3), task.sample_scenario(4)
    assert a == b
    assert a.params["shunt_xy"] != c.params["shunt_xy"]


@pytest.fixture(scope="module")
def expert_results(task):
    results = {}
    for seed in SEEDS:
        ws = task.build(task.sample_scenario(seed))
        try:
            task.expert(ws)
            results[seed] = task.check(ws)
        finally:
            ws.close()
    return results


def test_expert_inserts_the_shunt_on_at_least_9_of_10_seeds(expert_results):
    solved = [seed for seed, result in expert_results.items() if result.success]
    assert len(solved) >= 9, {seed: r.reason for seed, r in expert_results.items()}
    for seed in solved:
        m = expert_results[seed].metrics
        assert m["length_inside_mm"] >= MIN_LENGTH_INSIDE * 1e3
        assert m["held"] == 0.0


def test_shunt_left_on_the_pad_is_outside(task):
    ws = task.build(task.sample_scenario(1))
    try:
        ws.controller.hold(0.3)
        result = task.check(ws)
    finally:
        ws.close()
    assert not result.success
    assert "left outside" in result.reason
    assert result.metrics["length_inside_mm"] == 0.0


def pick_and_lift(task, ws):
    """The expert's first steps: grasp the middle across the shunt, lift by 8 mm."""
    ctl = ws.controller
    _, tube = task.geometries(ws)
    state = ShuntState(ws.model, ws.data, tube)
    middle, axis = state.centre(), state.axis_direction()
    yaw = yaw_of(axis) + math.pi / 2
    ctl.open_jaw(ARM)
    ctl.move_to(ARM, (middle[0], middle[1], middle[2] + 0.012), yaw=yaw)
    ctl.move_to(ARM, tuple(middle), yaw=yaw)
    ctl.close_jaw(ARM)
    ctl.move_to(ARM, (middle[0], middle[1], middle[2] + LIFT_HEIGHT), yaw=yaw)
    return tube, middle[2] + LIFT_HEIGHT, yaw


def test_shunt_dropped_beside_the_tube_is_outside(task):
    ws = task.build(task.sample_scenario(2))
    try:
        tube, z, yaw = pick_and_lift(task, ws)
        assert ws.grasped_object(ARM) == "shunt"
        ws.controller.move_to(ARM, (tube.opening_x + 0.01, tube.centre[1] - tube.outer_radius - 0.008, z + 0.01), yaw=yaw)
        ws.controller.open_jaw(ARM)
        ws.controller.hold(0.5)
        result = task.check(ws)
    finally:
        ws.close()
    assert not result.success
    assert result.metrics["length_inside_mm"] == 0.0


def test_shunt_still_held_is_not_a_success(task):
    ws = task.build(task.sample_scenario(4))
    try:
        pick_and_lift(task, ws)
        result = task.check(ws)
    finally:
        ws.close()
    assert not result.success
    assert "still held" in result.reason


def test_expert_trajectory_is_bitwise_identical_across_processes():
    first, second = trajectory_digest(TASK, 3), trajectory_digest(TASK, 3)
    assert len(first) == 64 and first == second
    assert trajectory_digest(TASK, 4) != first


def test_endoscope_sees_the_blue_shunt_and_the_green_tube(task):
    ws = task.build(task.sample_scenario(0))
    try:
        frame = ws.render()
    finally:
        ws.close()
    by_label = {label: frame.segmentation == i for i, label in frame.labels.items()}
    assert by_label["shunt"].sum() > 200 and by_label["tube"].sum() > 2000
    r, g, b = frame.rgb[by_label["shunt"]].astype(float).mean(axis=0)
    assert b > 1.5 * max(r, g)  # blue
    r, g, b = frame.rgb[by_label["tube"]].astype(float).mean(axis=0)
    assert g > r and g > b  # green
