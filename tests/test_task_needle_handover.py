"""Needle Handover: the expert hands the needle over; the checker rejects incomplete handovers."""

import numpy as np
import pytest

from sufia.records import ArmState, Event, ListSink
from sufia.sim.psm import ARM_LIMITS
from sufia.tasks.base import get_task
from sufia.tasks.needle_scene import NEEDLE, grasp_target, pick
from sufia.tasks.needles import needle_spec

TASK = get_task("needle_handover")


def test_registered_with_two_arms_and_the_papers_instruction():
    assert TASK.arms == ("PSM1", "PSM2")
    assert TASK.instruction.startswith("Pick up the needle with the arm closest to it")
    first_arms = {TASK.sample_scenario(seed).params["first_arm"] for seed in range(10)}
    assert first_arms == {"PSM1", "PSM2"}


def test_expert_hands_over_on_nine_of_ten_seeds():
    successes = 0
    for seed in range(10):
        with TASK.build(TASK.sample_scenario(seed)) as ws:
            ws.sink = sink = ListSink()
            TASK.expert(ws)
            result = TASK.check(ws)
            successes += result.success
            q = np.array([r.positions for r in sink.records if isinstance(r, ArmState)])
            assert np.all(q >= ARM_LIMITS[:, 0] - 1e-6) and np.all(q <= ARM_LIMITS[:, 1] + 1e-6)
            if result.success:
                first = ws.scenario.params["first_arm"]
                events = [(e.event, e.detail.get("arm")) for e in sink.records if isinstance(e, Event)]
                second = next(a for a in TASK.arms if a != first)
                assert events == [("grasp", first), ("grasp", second), ("release", first)]
    assert successes >= 9


@pytest.mark.parametrize("variant", ["N3", "N5"])
def test_expert_hands_over_other_needles(variant):
    with TASK.build(TASK.sample_scenario(4, variant)) as ws:
        TASK.expert(ws)
        assert TASK.check(ws).success


def _first_arm_lifts(ws):
    first = ws.scenario.params["first_arm"]
    point, yaw = grasp_target(ws, needle_spec("N1"), 0.5)
    pick(ws, first, point, yaw)
    ws.controller.move_to(first, (point[0], point[1], 0.045))
    return first


def test_checker_rejects_needle_never_handed_over():
    with TASK.build(TASK.sample_scenario(2)) as ws:
        first = _first_arm_lifts(ws)
        result = TASK.check(ws)
        assert ws.holders(NEEDLE) == [first]
        assert not result.success and "first arm" in result.reason


def test_checker_rejects_needle_left_on_the_table_and_needle_dropped():
    with TASK.build(TASK.sample_scenario(2)) as ws:
        assert not TASK.check(ws).success
        first = _first_arm_lifts(ws)
        ws.controller.open_jaw(first)
        ws.controller.hold(0.5)
        result = TASK.check(ws)
        assert not result.success and "not held" in result.reason


def test_checker_rejects_needle_held_by_both_arms():
    with TASK.build(TASK.sample_scenario(5)) as ws:
        # The expert, except that the first arm's jaw never opens (it starts open).
        first = ws.scenario.params["first_arm"]
        second = next(a for a in TASK.arms if a != first)
        original = ws.controller.open_jaw
        ws.controller.open_jaw = lambda arm: None if arm == first else original(arm)
        TASK.expert(ws)
        assert sorted(ws.holders(NEEDLE)) == sorted([first, second])
        result = TASK.check(ws)
        assert not result.success and "both arms" in result.reason
