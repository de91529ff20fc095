"""Needle Handover: the arm closest to the needle picks it up and carries it to a handover
location between the two arms; the other arm grasps it, then the first releases it.

Two arms: PSM1 on the right (+x), PSM2 on the left (-x). The needle (variant N1-N5, default N1)
starts flat on the pad within +/-30 mm in x and y of the point midway between the arms, with a
random yaw, all drawn from the seed.
"""

from __future__ import annotations

import re
from typing import ClassVar

import numpy as np

from sufia.perception.detections_text import parse_detections
from sufia.sim.scenario import Scenario
from sufia.sim.types import CheckResult
from sufia.sim.workspace import Workspace
from sufia.tasks.base import Criterion, Task
from sufia.tasks.needle_scene import (
    NEEDLE,
    build_needle_workspace,
    grasp_target,
    needle_lowest_point,
    pick,
    sample_needle_params,
)
from sufia.tasks.needles import VARIANTS, needle_spec
from sufia.tasks.plan_text import (
    APPROACH_HEIGHT_M,
    GRASP_DEPTH_M,
    HELD_VERIFY_TOLERANCE_M,
    Conversation,
    code,
    fmt,
    give_up,
    grasp_lines,
    observe,
    pick_needle,
)

OFF_TABLE_THRESHOLD = 0.010  # m: lowest needle point above the table for "off the table"
NOMINAL_POSITION = (0.0, 0.0)
HANDOVER_LOCATION = (0.0, 0.0, 0.045)  # where the first arm brings the needle's centre
HOME = {"PSM1": (0.05, 0.0, 0.06, 0.0), "PSM2": (-0.05, 0.0, 0.06, 0.0)}
SIDE = {"PSM1": 1.0, "PSM2": -1.0}  # +x is PSM1's (right) side
GRASP_FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
_FIRST_TIP_LINE = re.compile(r"move_gripper\(\d, \[\[[^\]]+\], \[(-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\]\]\)")


class NeedleHandover(Task):
    name = "needle_handover"
    instruction = (
        "Pick up the needle with the arm closest to it, move it directly to the handover location between the two "
        "arms, and keep holding the needle. Grasp the right side of the needle with the other robot arm, then right "
        "after that, release the needle from the first robot and stay put."
    )
    arms: ClassVar[tuple[str, ...]] = ("PSM1", "PSM2")
    variants = VARIANTS
    default_variant = "N1"
    success_criteria = (
        "At the end of the trial the needle is held by exactly one arm, which is not the arm closest to the needle at "
        f"the start, and its lowest point is at least {OFF_TABLE_THRESHOLD * 1000:.0f} mm above the table surface."
    )
    criteria = (
        Criterion("holders", "arms holding the needle (exactly one)", 1.0, at_most=True),
        Criterion("needle_lowest_point_m", "needle's lowest point above the table", OFF_TABLE_THRESHOLD, "mm", 1000.0,
                  for_prompt=f"at the end the needle is held by the second arm only, with its lowest point at least "
                             f"{OFF_TABLE_THRESHOLD:.3f} m ({OFF_TABLE_THRESHOLD * 1000:.0f} mm) above the table surface."),
    )
    tags = frozenset({"needle", "two-arm"})

    def sample_scenario(self, seed: int, variant: str | None = None, perturbations: tuple[dict, ...] = ()) -> Scenario:
        variant = self.resolve_variant(variant)
        params = sample_needle_params(seed, NOMINAL_POSITION)
        params["first_arm"] = first_arm_for(params["needle_position"])
        return Scenario(self.name, int(seed), variant, params, tuple(perturbations))

    def build(self, scenario: Scenario) -> Workspace:
        return build_needle_workspace(scenario, self.arms, HOME)

    def check(self, workspace: Workspace) -> CheckResult:
        spec = needle_spec(workspace.scenario.variant)
        first = workspace.scenario.params["first_arm"]
        holders = workspace.holders(NEEDLE)
        lowest = needle_lowest_point(workspace, spec)
        metrics = {"needle_lowest_point_m": lowest, "holders": float(len(holders))}
        if not holders:
            return CheckResult(False, f"needle is not held by any arm (lowest point {lowest * 1000:.1f} mm)", metrics)
        if len(holders) > 1:
            return CheckResult(False, f"needle still held by both arms ({', '.join(holders)}); the first arm did not release", metrics)
        if holders[0] == first:
            return CheckResult(False, f"needle still held only by the first arm {first}; it was not handed over", metrics)
        if lowest < OFF_TABLE_THRESHOLD:
            return CheckResult(False, f"needle held by {holders[0]} but only {lowest * 1000:.1f} mm above the table", metrics)
        return CheckResult(True, f"needle handed over from {first} to {holders[0]}, {lowest * 1000:.1f} mm above the table", metrics)

    def expert(self, workspace: Workspace) -> None:
        c = workspace.controller
        spec = needle_spec(workspace.scenario.variant)
        first = workspace.scenario.params["first_arm"]
        second = next(a for a in self.arms if a != first)
        # First arm: the grasp point furthest towards its own side.
        candidates = [grasp_target(workspace, spec, f) for f in GRASP_FRACTIONS]
        point, yaw = max(candidates, key=lambda cand: SIDE[first] * cand[0][0])
        pick(workspace, first, point, yaw)
        centre = workspace.object_pose(NEEDLE).position
        tip = workspace.tip_pose(first).position
        lift = (tip[0], tip[1], HANDOVER_LOCATION[2])
        handover = np.asarray(HANDOVER_LOCATION) + np.array([tip[0] - centre[0], tip[1] - centre[1], 0.0])
        c.move_through(first, [lift, tuple(handover)])
        c.hold(0.2)
        # Second arm: the grasp point furthest from the first arm's grip.
        held_tip = workspace.tip_pose(first).position
        candidates = [grasp_target(workspace, spec, f) for f in GRASP_FRACTIONS]
        point, yaw = max(candidates, key=lambda cand: np.linalg.norm(cand[0][:2] - held_tip[:2]))
        pick(workspace, second, point, yaw)
        c.open_jaw(first)
        tip = workspace.tip_pose(first).position
        c.move_to(first, (tip[0], tip[1], tip[2] + 0.01))
        c.hold(0.5)

    def reference_plan(self, conversation: Conversation) -> str:
        robots, last_step, last = conversation.robots, conversation.last_step, conversation.last
        if len(robots) < 2:
            return give_up("the handover needs two robots, and the prompt lists fewer")
        if last_step == "first-grasp" and "MISMATCH" not in last and "detect_object('needle')" in last:
            return _plan_second_grasp(conversation)
        if last_step != "locate" or "detect_object('needle')" not in last:
            return observe("locate", "needle", "locate the needle to decide which arm is closest to it",
                           prefix=["open_gripper(0)", "open_gripper(1)"] if last_step else [])
        needle = pick_needle(parse_detections(last, "needle"))
        if needle is None:
            return give_up("the needle is not visible to the perception module")
        if not needle.grasps:
            return give_up("the perception module gave no grasp point on the needle")
        first = min(robots, key=lambda i: float(np.linalg.norm(robots[i][:2] - needle.position[:2])))
        side = np.sign(robots[first][0] - np.mean([p[0] for p in robots.values()])) or 1.0
        grasp = max(needle.grasps, key=lambda g: side * g.position[0])
        handover_xy = np.mean([p[:2] for p in robots.values()], axis=0)
        offset = grasp.position[:2] - needle.position[:2]
        height = HANDOVER_LOCATION[2]
        tip_at_handover = np.array([*(handover_xy + offset), height])
        needle_at_handover = np.array([*handover_xy, height + (needle.position[2] - grasp.position[2])])
        return (
            f"Step: first-grasp\nPlan: robot {first} is closest to the needle, so it grasps the needle on its own side,\n"
            "lifts it and carries it to the handover location midway between the arms. There I verify the needle\n"
            "and detect it again so the other arm can grasp it.\n\n"
            + code(
                grasp_lines(first, needle, grasp.position, grasp.yaw)
                + [
                    f"    move_gripper({first}, [{fmt([grasp.position[0], grasp.position[1], height])}, {fmt(tip_at_handover)}])",
                    f"    if verify_object('needle', {fmt(needle_at_handover)}, tolerance={HELD_VERIFY_TOLERANCE_M}):",
                    "        detect_object('needle')",
                ]
            )
        )


def _plan_second_grasp(conversation: Conversation) -> str:
    robots, last = conversation.robots, conversation.last
    first_answer = conversation.answer_starting("Step: first-grasp")
    closest = None if first_answer is None else re.search(r"robot (\d+) is closest", first_answer)
    if first_answer is None or closest is None:
        raise ValueError("the second grasp is planned after a first-grasp answer naming the closest robot")
    first = int(closest.group(1))
    second = next(i for i in sorted(robots) if i != first)
    needle = pick_needle(parse_detections(last, "needle"))
    if needle is None or not needle.grasps:
        return give_up("the needle is not visible at the handover location")
    side = np.sign(robots[second][0] - robots[first][0]) or 1.0
    grasp = max(needle.grasps, key=lambda g: side * g.position[0])
    target = grasp.position - [0, 0, GRASP_DEPTH_M]
    return (
        f"Step: second-grasp\nPlan: robot {second} grasps the needle on its own side while robot {first} holds it,\n"
        f"then robot {first} releases it and moves up slightly; robot {second} stays put.\n\n"
        + code(
            [
                f"open_gripper({second})",
                f"rotate_gripper({second}, {grasp.yaw:.4f})",
                f"move_gripper({second}, [{fmt(grasp.position + [0, 0, APPROACH_HEIGHT_M])}, {fmt(target)}])",
                f"close_gripper({second})",
                f"open_gripper({first})",
                f"move_gripper({first}, [{fmt(_first_tip(first_answer) + [0, 0, 0.01])}])",
                f"if verify_object('needle', {fmt(needle.position)}, tolerance={HELD_VERIFY_TOLERANCE_M}):",
                "    task_completed()",
            ]
        )
    )


def _first_tip(first_answer: str) -> np.ndarray:
    """Where the first arm's tip was sent at the handover location (read back from that answer)."""
    found = _FIRST_TIP_LINE.search(first_answer)
    if found is None:
        raise ValueError("the first-grasp answer does not move the first arm to the handover point")
    return np.array([float(found.group(i)) for i in (1, 2, 3)])


def first_arm_for(needle_xy) -> str:
    """The arm closest to the needle: the RCMs are mirror images about x = 0."""
    return "PSM1" if needle_xy[0] >= 0 else "PSM2"
