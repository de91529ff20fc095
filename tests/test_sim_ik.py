"""IK and Cartesian control: reachable targets are reached, unreachable ones refused cleanly."""

import numpy as np
import pytest

from sufia.errors import ReachError
from sufia.sim.psm import ARM_LIMITS
from sufia.tasks.base import get_task


@pytest.fixture(scope="module")
def workspace():
    task = get_task("needle_handover")
    with task.build(task.sample_scenario(0)) as ws:
        yield ws


def _targets(seed, count):
    rng = np.random.default_rng(seed)
    lows, highs = np.array([-0.04, -0.04, 0.006]), np.array([0.05, 0.04, 0.07])
    return [(rng.uniform(lows, highs), rng.uniform(-np.pi, np.pi)) for _ in range(count)]


def test_ik_solutions_reach_targets_exactly_and_within_limits(workspace):
    for arm in ("PSM1", "PSM2"):
        for target, yaw in _targets(1, 40):
            if arm == "PSM2":
                target = target * np.array([-1.0, 1.0, 1.0])
            q = workspace.controller.solve_ik(arm, target, yaw)
            position, rotation = workspace.ik[arm].forward(q)
            assert np.linalg.norm(position - target) < 1e-5
            assert rotation[2, 2] == pytest.approx(-1.0, abs=1e-6)  # pointing down
            closing = rotation[:, 0]
            assert abs(closing[0] * np.sin(yaw) - closing[1] * np.cos(yaw)) < 1e-5  # yaw or yaw + pi
            assert np.all(q >= ARM_LIMITS[:, 0]) and np.all(q <= ARM_LIMITS[:, 1])


def test_controller_moves_tip_to_targets_within_half_a_millimetre(workspace):
    c = workspace.controller
    for target, yaw in _targets(2, 6):
        c.move_to("PSM1", target, yaw, speed=0.08)
        assert np.linalg.norm(workspace.tip_pose("PSM1").position - target) < 0.5e-3
        rotation = workspace.tip_rotation("PSM1")
        assert abs(rotation[0, 0] * np.sin(yaw) - rotation[1, 0] * np.cos(yaw)) < 0.01


def test_move_follows_a_straight_line(workspace):
    c = workspace.controller
    start, end = np.array([0.03, -0.02, 0.04]), np.array([-0.01, 0.03, 0.02])
    c.move_to("PSM1", start, 0.0, speed=0.08)
    # Sample the tip during the move through the recorded arm states.
    from sufia.records import ArmState, ListSink

    workspace.sink = sink = ListSink()
    try:
        c.move_to("PSM1", end, speed=0.02)
    finally:
        from sufia.records import NullSink

        workspace.sink = NullSink()
    tips = np.array([r.tip_position for r in sink.records if isinstance(r, ArmState) and r.arm == "PSM1"])
    direction = (end - start) / np.linalg.norm(end - start)
    offsets = tips - start
    off_line = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
    assert len(tips) > 50
    assert off_line.max() < 0.5e-3
    speeds = np.linalg.norm(np.diff(tips, axis=0), axis=1) / 0.02
    assert speeds.max() < 0.02 * 1.2


@pytest.mark.parametrize(
    "target, words",
    [
        ((0.0, 0.0, -0.01), "inside the table"),
        ((-0.25, 0.0, 0.02), "outside the workspace"),
        ((0.1, 0.15, 0.05), "past a joint limit (PSM1_psm_pitch_end_joint"),
        ((-0.08, 0.0, 0.14), "past a joint limit (PSM1_psm_tool_yaw_joint"),
    ],
)
def test_unreachable_targets_are_refused_and_the_arm_stays(workspace, target, words):
    c = workspace.controller
    c.move_to("PSM1", (0.02, 0.0, 0.04), 0.0)
    before_q, before_t = workspace.joint_positions("PSM1"), workspace.sim_time
    with pytest.raises(ReachError) as info:
        c.move_to("PSM1", target, 0.3)
    message = str(info.value)
    assert "PSM1" in message and words in message
    assert f"{target[0]:.4f}" in message and f"{target[2]:.4f}" in message
    assert workspace.sim_time == before_t
    assert np.array_equal(workspace.joint_positions("PSM1"), before_q)


def test_a_path_through_an_unreachable_region_is_refused_before_moving(workspace):
    c = workspace.controller
    c.move_to("PSM1", (0.02, 0.0, 0.04), 0.0)
    before_q = workspace.joint_positions("PSM1")
    # The first waypoint is reachable, the second lies beyond the pitch limit.
    with pytest.raises(ReachError, match="PSM1"):
        c.move_through("PSM1", [(0.0, 0.05, 0.03), (0.1, 0.15, 0.05)])
    assert np.array_equal(workspace.joint_positions("PSM1"), before_q)


def test_repeated_turns_never_wind_the_tool_roll_past_its_limit(workspace):
    c = workspace.controller
    c.move_to("PSM1", (0.02, 0.0, 0.04), 0.0)
    yaw = 0.0
    for _ in range(12):  # 12 quarter turns the same way: three full turns of the jaw
        yaw += 1.5
        c.rotate("PSM1", yaw)
        roll = workspace.joint_positions("PSM1")[3]
        assert ARM_LIMITS[3, 0] <= roll <= ARM_LIMITS[3, 1]
        closing = workspace.tip_rotation("PSM1")[:, 0]
        assert abs(closing[0] * np.sin(yaw) - closing[1] * np.cos(yaw)) < 0.01


def test_path_ik_matches_the_per_sample_solve_bit_for_bit(workspace):
    """Moves plan all their samples' analytic IK at once (ArmIK.plan_down); each sample must come
    out exactly as solve_down gives it, errors included, or recorded trials would stop replaying."""
    rng = np.random.default_rng(7)
    lows, highs = np.array([-0.08, -0.08, -0.01]), np.array([0.08, 0.08, 0.12])  # some unreachable
    solved = refused = 0
    for arm in ("PSM1", "PSM2"):
        ik = workspace.ik[arm]
        for _ in range(12):
            start, end = rng.uniform(lows, highs), rng.uniform(lows, highs)
            yaw0, yaw1 = rng.uniform(-4, 4, 2)
            fractions = np.arange(1, 41) / 40
            path = ik.plan_down(start + fractions[:, None] * (end - start), yaw0 + fractions * (yaw1 - yaw0))
            seed_single = seed_path = workspace.arm_target(arm)
            for i in range(40):
                s = (i + 1) / 40
                try:
                    seed_single = ik.solve_down(start + s * (end - start), yaw0 + s * (yaw1 - yaw0), seed_single)
                    single = seed_single.tobytes()
                except ReachError as exc:
                    single = str(exc)
                try:
                    seed_path = path.solve(i, seed_path)
                    batched = seed_path.tobytes()
                except ReachError as exc:
                    batched = str(exc)
                assert batched == single
                solved, refused = solved + isinstance(single, bytes), refused + isinstance(single, str)
    assert solved > 500 and refused > 10  # both kinds of sample were compared
