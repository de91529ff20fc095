"""A throw-away task that lives outside sufia: lift a small block off the tissue pad.

It is one module and one MJCF file (throwaway_block.xml), declared to sufia the way a third-party
package declares a task: an entry point in the ``sufia.tasks`` group of its own distribution
metadata (tests/test_plugin_task.py writes that metadata into a temporary directory).
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import mujoco
import numpy as np

from sufia.perception.detections_text import parse_detections
from sufia.sim.scenario import Scenario
from sufia.sim.scene import PAD_TOP, SceneObject, build_scene
from sufia.sim.types import CheckResult
from sufia.sim.workspace import Workspace
from sufia.tasks.base import Task
from sufia.tasks.plan_text import (
    GRASP_DEPTH_M,
    Conversation,
    box_axis_yaw,
    code,
    fmt,
    give_up,
    half_turn,
    observe,
)

MJCF = Path(__file__).with_suffix(".xml")
BLOCK = "block"  # the scene object (what detect_object is asked for)
PREFIX = "throwaway_"  # the asset's names in the scene: body "throwaway_block", ...
HALF_HEIGHT = 0.0015  # the block's half size along z (throwaway_block.xml)
LIFT_THRESHOLD = 0.015  # success: the block's lowest point at least this far above the table
LIFT = 0.03
HOME = {"PSM1": (0.05, 0.0, 0.06, 0.0)}


def add_block(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """The asset, its pose set from the scenario, attached to the scene's spec."""
    asset = mujoco.MjSpec.from_file(str(MJCF))
    x, y = scenario.params["position"]
    yaw = scenario.params["yaw"]
    block = asset.body(BLOCK)
    block.pos = [x, y, PAD_TOP + HALF_HEIGHT]
    block.quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    spec.worldbody.add_frame().attach_body(block, PREFIX, "")


class ThrowawayBlockLift(Task):
    name = "throwaway_block_lift"
    arms = ("PSM1",)
    instruction = "Pick up the block and lift it."
    success_criteria = f"The block's lowest point is at least {LIFT_THRESHOLD * 1000:.0f} mm above the table and PSM1 holds it."
    tags = frozenset({"one-arm", "test"})

    def sample_scenario(self, seed, variant=None, perturbations=()):
        self.resolve_variant(variant)
        rng = np.random.default_rng(seed)
        x, y = rng.uniform(-0.015, 0.015, size=2)
        params = {"position": [0.01 + float(x), float(y)], "yaw": float(rng.uniform(-0.6, 0.6))}
        return Scenario(self.name, int(seed), None, params, tuple(perturbations))

    def build(self, scenario: Scenario) -> Workspace:
        objects = [SceneObject(BLOCK, BLOCK, body=PREFIX + BLOCK, graspable=True)]
        return Workspace(build_scene(self.arms, objects, builders=[partial(add_block, scenario=scenario)]), scenario, HOME)

    def check(self, workspace: Workspace) -> CheckResult:
        lowest = float(workspace.object_pose(BLOCK).position[2]) - HALF_HEIGHT
        held = workspace.grasped_object("PSM1") == BLOCK
        metrics = {"block_lowest_point_m": lowest, "held": float(held)}
        if not held:
            return CheckResult(False, f"block not held (lowest point {lowest * 1000:.1f} mm)", metrics)
        if lowest < LIFT_THRESHOLD:
            return CheckResult(False, f"block held but only {lowest * 1000:.1f} mm above the table", metrics)
        return CheckResult(True, f"block held {lowest * 1000:.1f} mm above the table", metrics)

    def expert(self, workspace: Workspace) -> None:
        ctl = workspace.controller
        centre = workspace.object_pose(BLOCK).position
        yaw = workspace.scenario.params["yaw"] + math.pi / 2  # jaws close across the block
        ctl.open_jaw("PSM1")
        ctl.move_to("PSM1", (centre[0], centre[1], centre[2] + 0.02), yaw)
        ctl.move_to("PSM1", (centre[0], centre[1], centre[2] - GRASP_DEPTH_M), speed=0.015)
        ctl.close_jaw("PSM1")
        ctl.move_to("PSM1", (centre[0], centre[1], centre[2] + LIFT))
        ctl.hold(0.3)

    def reference_plan(self, conversation: Conversation) -> str:
        last = conversation.last
        if conversation.last_step != "locate" or "detect_object('block')" not in last:
            return observe("locate", "block", "locate the block")
        blocks = parse_detections(last, "block")
        if not blocks:
            return give_up("the block is not visible to the perception module")
        block = blocks[0]
        yaw = half_turn(box_axis_yaw(block) + math.pi / 2)
        grasp = block.position - [0, 0, GRASP_DEPTH_M]
        return (
            "Step: lift\nPlan: grasp the block across its long axis and lift it.\n\n"
            + code(
                [
                    "open_gripper(0)",
                    f"move_gripper(0, [{fmt(grasp + [0, 0, 0.02])}])",
                    f"rotate_gripper(0, {yaw:.4f})",
                    f"move_gripper(0, [{fmt(grasp)}])",
                    "close_gripper(0)",
                    f"move_gripper(0, [{fmt(grasp + [0, 0, LIFT])}])",
                    f"if verify_object('block', {fmt(block.position + [0, 0, LIFT])}, tolerance=0.015):",
                    "    task_completed()",
                ]
            )
        )
