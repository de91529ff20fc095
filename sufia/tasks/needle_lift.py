"""Needle Lift: one PSM picks up a suture needle lying on the tissue pad and lifts it.

The needle (variant N1-N5, default N1) starts flat on the pad at a random position within
+/-30 mm in x and y of a nominal point in PSM1's reach, with a random yaw, all drawn from the seed.
"""

from __future__ import annotations

from typing import ClassVar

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
    HELD_VERIFY_TOLERANCE_M,
    Conversation,
    code,
    fmt,
    give_up,
    grasp_lines,
    observe,
    pick_needle,
)

LIFT_THRESHOLD = 0.020  # m: the needle's lowest point must be at least this far above the table
NOMINAL_POSITION = (0.01, 0.0)
HOME = {"PSM1": (0.05, 0.0, 0.06, 0.0)}
EXPERT_LIFT_HEIGHT = 0.045  # tip height the expert lifts to
PLAN_LIFT_HEIGHT = 0.03  # the reference plan lifts this far: clears the 20 mm threshold with margin


class NeedleLift(Task):
    name = "needle_lift"
    instruction = "Pick up the needle and lift it."
    arms: ClassVar[tuple[str, ...]] = ("PSM1",)
    variants = VARIANTS
    default_variant = "N1"
    success_criteria = (
        f"At the end of the trial the needle's lowest point is at least {LIFT_THRESHOLD * 1000:.0f} mm above the "
        "table surface and the needle is held by a gripper (grasp engaged)."
    )
    criteria = (
        Criterion("held", "needle held by a gripper", 1.0),
        Criterion("needle_lowest_point_m", "needle's lowest point above the table", LIFT_THRESHOLD, "mm", 1000.0,
                  for_prompt=f"the needle must end held in the gripper with its lowest point at least "
                             f"{LIFT_THRESHOLD:.3f} m ({LIFT_THRESHOLD * 1000:.0f} mm) above the table surface."),
    )
    tags = frozenset({"needle", "one-arm"})

    def sample_scenario(self, seed: int, variant: str | None = None, perturbations: tuple[dict, ...] = ()) -> Scenario:
        variant = self.resolve_variant(variant)
        return Scenario(self.name, int(seed), variant, sample_needle_params(seed, NOMINAL_POSITION), tuple(perturbations))

    def build(self, scenario: Scenario) -> Workspace:
        return build_needle_workspace(scenario, self.arms, HOME)

    def check(self, workspace: Workspace) -> CheckResult:
        spec = needle_spec(workspace.scenario.variant)
        lowest = needle_lowest_point(workspace, spec)
        holders = workspace.holders(NEEDLE)
        metrics = {"needle_lowest_point_m": lowest, "held": float(bool(holders))}
        if not holders:
            return CheckResult(False, f"needle is not held by a gripper (lowest point {lowest * 1000:.1f} mm)", metrics)
        if lowest < LIFT_THRESHOLD:
            return CheckResult(
                False, f"needle held by {holders[0]} but only {lowest * 1000:.1f} mm above the table (< {LIFT_THRESHOLD * 1000:.0f} mm)", metrics
            )
        return CheckResult(True, f"needle held by {holders[0]}, lowest point {lowest * 1000:.1f} mm above the table", metrics)

    def expert(self, workspace: Workspace) -> None:
        arm = self.arms[0]
        spec = needle_spec(workspace.scenario.variant)
        point, yaw = grasp_target(workspace, spec, 0.5)
        pick(workspace, arm, point, yaw)
        workspace.controller.move_to(arm, (point[0], point[1], EXPERT_LIFT_HEIGHT))
        workspace.controller.hold(0.5)

    def reference_plan(self, conversation: Conversation) -> str:
        last = conversation.last
        if conversation.last_step != "locate" or "detect_object('needle')" not in last:
            return observe("locate", "needle", "first locate the needle; detect_object prints what it finds")
        needle = pick_needle(parse_detections(last, "needle"))
        if needle is None:
            return give_up("the needle is not visible to the perception module")
        if not needle.grasps:
            return give_up("the perception module gave no grasp point on the needle")
        grasp = needle.grasps[0]
        lifted = needle.position + [0, 0, PLAN_LIFT_HEIGHT]
        return (
            "Step: lift\nPlan:\n1. Open the gripper and align its yaw with the grasp point.\n2. Move above the grasp point.\n"
            "3. Verify the needle is still where it was detected.\n4. Descend to the grasp point and close the gripper.\n"
            "5. Lift the needle.\n6. Verify it was lifted, then report completion.\n\n"
            + code(
                grasp_lines(0, needle, grasp.position, grasp.yaw)
                + [
                    f"    move_gripper(0, [{fmt(grasp.position + [0, 0, PLAN_LIFT_HEIGHT])}])",
                    f"    if verify_object('needle', {fmt(lifted)}, tolerance={HELD_VERIFY_TOLERANCE_M}):",
                    "        task_completed()",
                ]
            )
        )
