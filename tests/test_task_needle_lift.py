"""Needle Lift: the expert solves it, the checker rejects failed end states, limits are respected."""

import numpy as np
import pytest

from sufia.errors import UnknownName
from sufia.records import ArmState, ListSink
from sufia.sim.psm import ARM_LIMITS
from sufia.sim.scene import PAD_TOP
from sufia.tasks.base import get_task, task_names
from sufia.tasks.needle_scene import NEEDLE, grasp_target, needle_lowest_point, pick
from sufia.tasks.needles import VARIANTS, needle_spec

TASK = get_task("needle_lift")


def _solve(seed, variant="N1"):
    with TASK.build(TASK.sample_scenario(seed, variant)) as ws:
        ws.sink = sink = ListSink()
        TASK.expert(ws)
        return TASK.check(ws), sink.records


def test_registered_with_the_papers_instruction_and_variants():
    assert "needle_lift" in task_names()
    assert TASK.instruction == "Pick up the needle and lift it."
    assert TASK.variants == ("N1", "N2", "N3", "N4", "N5") and TASK.default_variant == "N1"
    assert "20 mm" in TASK.success_criteria
    with pytest.raises(UnknownName, match="N1, N2, N3, N4, N5"):
        TASK.sample_scenario(0, "N7")


def test_scenarios_vary_within_thirty_millimetres_of_the_nominal_point():
    positions = np.array([TASK.sample_scenario(seed).params["needle_position"] for seed in range(50)])
    nominal = np.array(TASK.sample_scenario(0).params["nominal_position"])
    assert np.abs(positions - nominal).max() <= 0.03
    assert np.ptp(positions, axis=0).min() > 0.03


def test_expert_solves_nine_of_ten_seeds_and_never_exceeds_a_joint_limit():
    successes = 0
    for seed in range(10):
        result, records = _solve(seed)
        successes += result.success
        q = np.array([r.positions for r in records if isinstance(r, ArmState)])
        assert np.all(q >= ARM_LIMITS[:, 0] - 1e-6) and np.all(q <= ARM_LIMITS[:, 1] + 1e-6)
    assert successes >= 9


@pytest.mark.parametrize("variant", VARIANTS[1:])
def test_expert_solves_every_needle_variant(variant):
    assert all(_solve(seed, variant)[0].success for seed in (11, 12))


def test_checker_rejects_needle_left_on_the_table():
    with TASK.build(TASK.sample_scenario(3)) as ws:
        ws.controller.move_to("PSM1", (0.0, 0.0, 0.05))
        result = TASK.check(ws)
        assert not result.success and "not held" in result.reason
        assert result.metrics["needle_lowest_point_m"] == pytest.approx(PAD_TOP, abs=5e-4)  # lying on the pad


def test_checker_rejects_a_dropped_needle():
    with TASK.build(TASK.sample_scenario(3)) as ws:
        TASK.expert(ws)
        assert TASK.check(ws).success
        ws.controller.open_jaw("PSM1")
        ws.controller.hold(0.5)
        result = TASK.check(ws)
        assert not result.success
        assert needle_lowest_point(ws, needle_spec("N1")) < 0.01


def test_checker_rejects_a_needle_held_but_not_lifted_high_enough():
    with TASK.build(TASK.sample_scenario(3)) as ws:
        point, yaw = grasp_target(ws, needle_spec("N1"), 0.5)
        pick(ws, "PSM1", point, yaw)
        ws.controller.move_to("PSM1", (point[0], point[1], point[2] + 0.01))
        result = TASK.check(ws)
        assert ws.grasped_object("PSM1") == NEEDLE
        assert not result.success and "above the table" in result.reason
