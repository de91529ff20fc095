"""vessel_dilation in the full simulated workspace: the expert through the controller, the checker on real end states."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tasks2_helpers import trajectory_digest

from sufia.tasks.base import get_task, task_names
from sufia.tasks.vessel_dilation import ARM, GRASP_BELOW_LEFT_POINT, MIN_RIM_DISPLACEMENT, RIM_OBJECT

TASK = "vessel_dilation"
SEEDS = range(10)


@pytest.fixture(scope="module")
def task():
    return get_task(TASK)


def test_registered_with_the_papers_instruction(task):
    assert TASK in task_names()
    assert task.arms == ("PSM1",)
    assert task.instruction.startswith("Grasp the vessel from its leftmost side with robot 0")
    assert "15 millimeters below the left point" in task.instruction
    assert "4 mm" in task.success_criteria


def test_scenario_is_a_function_of_the_seed(task):
    a, b, c = task.sample_scenario(3), task.sample_scenario(3), task.sample_scenario(4)
    assert a == b
    assert a.params != c.params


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


def test_expert_dilates_the_vessel_on_at_least_9_of_10_seeds(expert_results):
    solved = [seed for seed, result in expert_results.items() if result.success]
    assert len(solved) >= 9, {seed: r.reason for seed, r in expert_results.items()}
    for seed in solved:
        m = expert_results[seed].metrics
        assert m["rim_displacement_mm"] >= MIN_RIM_DISPLACEMENT * 1e3
        assert m["area_increase_pct"] > 3.0  # the opening really grew
        assert m["held"] == 1.0


def test_untouched_vessel_is_not_dilated(task):
    ws = task.build(task.sample_scenario(1))
    try:
        ws.controller.hold(0.3)
        result = task.check(ws)
    finally:
        ws.close()
    assert not result.success
    assert "not stretched" in result.reason
    assert abs(result.metrics["rim_displacement_mm"]) < 0.2


def grasp_vessel(task, ws):
    """The expert's first steps: grasp the leftmost stave 15 mm below the left point."""
    ctl = ws.controller
    left = task.state(ws).left_point()
    grasp = left - np.array([0.0, 0.0, GRASP_BELOW_LEFT_POINT])
    ctl.open_jaw(ARM)
    ctl.move_to(ARM, (grasp[0], grasp[1], left[2] + 0.012), yaw=0.0)
    ctl.move_to(ARM, tuple(grasp), yaw=0.0)
    ctl.close_jaw(ARM)
    return grasp


def test_a_short_pull_is_not_a_full_dilation(task):
    ws = task.build(task.sample_scenario(2))
    try:
        grasp = grasp_vessel(task, ws)
        assert ws.grasped_object(ARM) == RIM_OBJECT
        ws.controller.move_to(ARM, (grasp[0] - 0.002, grasp[1], grasp[2]), yaw=0.0)
        ws.controller.hold(0.3)
        result = task.check(ws)
    finally:
        ws.close()
    assert not result.success
    assert 1.0 < result.metrics["rim_displacement_mm"] < 3.0


def test_letting_go_after_pulling_fails_and_the_vessel_springs_back(task):
    ws = task.build(task.sample_scenario(5))
    try:
        grasp = grasp_vessel(task, ws)
        ws.controller.move_to(ARM, (grasp[0] - 0.005, grasp[1], grasp[2]), yaw=0.0)
        stretched = task.check(ws)
        ws.controller.open_jaw(ARM)
        ws.controller.move_to(ARM, (grasp[0] - 0.005, grasp[1], grasp[2] + 0.03), yaw=0.0)
        ws.controller.hold(0.5)
        released = task.check(ws)
    finally:
        ws.close()
    assert stretched.success, stretched.reason
    assert not released.success
    assert released.metrics["rim_displacement_mm"] < 0.5  # elastic: it springs back


def test_jaws_not_turned_across_the_wall_do_not_dilate_it(task):
    """The paper's vessel_dilation planning failure: the gripper is not rotated to the rim."""
    ws = task.build(task.sample_scenario(7))
    try:
        ctl = ws.controller
        unrotated = math.pi / 2  # the home yaw: jaws close along the wall instead of across it
        left = task.state(ws).left_point()
        grasp = left - np.array([0.0, 0.0, GRASP_BELOW_LEFT_POINT])
        ctl.open_jaw(ARM)
        ctl.move_to(ARM, (grasp[0], grasp[1], left[2] + 0.012), yaw=unrotated)
        ctl.move_to(ARM, tuple(grasp), yaw=unrotated)
        ctl.close_jaw(ARM)
        ctl.move_to(ARM, (grasp[0] - 0.005, grasp[1], grasp[2]), yaw=unrotated)
        ctl.hold(0.3)
        result = task.check(ws)
    finally:
        ws.close()
    assert not result.success
    assert result.metrics["rim_displacement_mm"] < 3.5


def test_grasping_beside_the_rim_grasps_nothing(task):
    ws = task.build(task.sample_scenario(6))
    try:
        left = task.state(ws).left_point()
        ctl = ws.controller
        ctl.open_jaw(ARM)
        ctl.move_to(ARM, (left[0] - 0.012, left[1], left[2] + 0.012), yaw=0.0)
        ctl.move_to(ARM, (left[0] - 0.012, left[1], left[2] - GRASP_BELOW_LEFT_POINT), yaw=0.0)
        ctl.close_jaw(ARM)
        ctl.move_to(ARM, (left[0] - 0.017, left[1], left[2] - GRASP_BELOW_LEFT_POINT), yaw=0.0)
        held = ws.grasped_object(ARM)
        result = task.check(ws)
    finally:
        ws.close()
    assert held is None
    assert not result.success


def test_expert_trajectory_is_bitwise_identical_across_processes():
    first, second = trajectory_digest(TASK, 3), trajectory_digest(TASK, 3)
    assert len(first) == 64 and first == second
    assert trajectory_digest(TASK, 4) != first


def vessel_pixels(frame) -> dict[int, int]:
    return {i: int((frame.segmentation == i).sum()) for i, label in frame.labels.items() if label == "vessel"}


def test_endoscope_sees_one_yellow_vessel_and_hiding_it_removes_it(task):
    ws = task.build(task.sample_scenario(0))
    try:
        frame = ws.render()
    finally:
        ws.close()
    visible = {i: n for i, n in vessel_pixels(frame).items() if n}
    assert len(visible) == 1 and next(iter(visible.values())) > 500
    (instance,) = visible
    r, g, b = frame.rgb[frame.segmentation == instance].astype(float).mean(axis=0)
    assert r > 120 and g > 100 and b < 0.6 * g  # yellow
    hidden = task.build(task.sample_scenario(0, perturbations=({"kind": "hide_object", "object": "vessel"},)))
    try:
        assert sum(vessel_pixels(hidden.render()).values()) == 0
    finally:
        hidden.close()


def test_cli_solves_the_task_and_prints_only_json():
    import json
    import subprocess
    import sys

    sufia = [sys.executable, "-c", "from sufia.cli.main import main; main()"]
    out = subprocess.run(sufia + ["sim", "solve", "--task", TASK, "--seed", "3", "--format", "json"], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout)
    assert result["task"] == TASK and result["seed"] == 3 and result["success"] is True
    assert result["sim_time_s"] > 1.0 and result["wall_time_s"] < result["sim_time_s"]
    refused = subprocess.run(sufia + ["sim", "solve", "--task", TASK, "--variant", "N1"], capture_output=True, text=True)
    assert refused.returncode == 2 and "N1" in refused.stderr
