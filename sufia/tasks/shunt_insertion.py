"""shunt_insertion: lift a small shunt from the middle and slide it into a large tube's left opening.

The shunt (blue) lies on the tissue pad left of the large tube (light green), whose axis runs
along world x, 8 mm above the lying shunt's axis (sufia/sim/tubes.py), so the instruction's
"lift by 8 mm and move horizontally" lines the shunt up with the bore.
"""

from __future__ import annotations

import math
from functools import partial

import mujoco
import numpy as np

from sufia.perception.detections_text import parse_detections
from sufia.sim.phantoms import PHANTOM_NOMINAL_XY, build_workspace, yaw_closing_along
from sufia.sim.psm import JAW_HALF_WIDTH
from sufia.sim.scenario import Scenario
from sufia.sim.scene import PAD_TOP, SceneObject
from sufia.sim.tubes import (
    LIFT_HEIGHT,
    SHUNT_BODY,
    TUBE_BODY,
    LargeTubeGeometry,
    ShuntGeometry,
    ShuntState,
    add_large_tube,
    add_shunt,
    tube_for_shunt,
)
from sufia.sim.types import CheckResult
from sufia.sim.workspace import Workspace
from sufia.tasks.base import Criterion, Task
from sufia.tasks.plan_text import (
    GRASP_DEPTH_M,
    Conversation,
    box_axis_yaw,
    code,
    fmt,
    give_up,
    half_turn,
    observe,
    world_extent,
)

ARM = "PSM1"
MIN_LENGTH_INSIDE = 0.008  # success: at least this much of the shunt's length lies inside the bore
SETTLE_S = 0.5  # the checker lets the scene settle this long (on a copy) before measuring
SHUNT_JITTER = 0.006  # +- metres in x and y
YAW_JITTER = 0.35  # +- radians about the bore's direction
SHUNT_OFFSET = (-0.045, -0.004)  # nominal shunt centre relative to the tube centre
APPROACH_GAP = 0.005  # the shunt's tip stops this far left of the opening before insertion
JAW_CLEARANCE = 0.002  # the jaws stop this far short of the opening's face
PLAN_JAW_CLEARANCE = 0.004  # the reference plan, which sees only the tube's box, keeps the jaws this far off its face


def geometries(scenario: Scenario, base_z: float) -> tuple[ShuntGeometry, LargeTubeGeometry]:
    p = scenario.params
    shunt = ShuntGeometry(position=(p["shunt_xy"][0], p["shunt_xy"][1]), yaw=p["shunt_yaw"], base_z=base_z)
    return shunt, tube_for_shunt((p["tube_xy"][0], p["tube_xy"][1]), shunt)


def sample_shunt_params(seed: int, nominal_xy: tuple[float, float]) -> dict:
    rng = np.random.default_rng(seed)
    tube_xy = (nominal_xy[0] - SHUNT_OFFSET[0] / 2, nominal_xy[1])
    dx, dy = rng.uniform(-SHUNT_JITTER, SHUNT_JITTER, size=2)
    yaw = rng.uniform(-YAW_JITTER, YAW_JITTER)
    return {
        "tube_xy": [round(tube_xy[0], 6), round(tube_xy[1], 6)],
        "shunt_xy": [round(tube_xy[0] + SHUNT_OFFSET[0] + dx, 6), round(tube_xy[1] + SHUNT_OFFSET[1] + dy, 6)],
        "shunt_yaw": round(float(yaw), 6),
    }


def settled_copy(model: mujoco.MjModel, data: mujoco.MjData, seconds: float) -> mujoco.MjData:
    """A copy of the state advanced ``seconds`` with the controls held; the trial's own state is untouched."""
    copy = mujoco.MjData(model)
    mujoco.mj_copyData(copy, model, data)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, copy)
    return copy


def check_shunt(state: ShuntState, held_by_arm: bool) -> CheckResult:
    """The documented success test on a (settled) state; see ShuntInsertion.success_criteria."""
    inside = state.length_inside()
    lead = state.leading_end()
    depth = state.depth_past_opening(lead)
    metrics = {
        "length_inside_mm": round(inside * 1e3, 3),
        "leading_end_depth_mm": round(depth * 1e3, 3),
        "leading_end_axis_distance_mm": round(state.distance_from_axis(lead) * 1e3, 3),
        "held": float(held_by_arm),
    }
    if held_by_arm:
        return CheckResult(False, f"shunt still held by {ARM}; it must be released", metrics)
    if inside < MIN_LENGTH_INSIDE:
        where = "dropped outside the tube" if depth > 0 else "left outside the tube"
        return CheckResult(False, f"shunt {where}: {inside * 1e3:.1f} mm inside the bore (< {MIN_LENGTH_INSIDE * 1e3:.0f} mm)", metrics)
    return CheckResult(True, f"shunt inside the large tube: {inside * 1e3:.1f} mm of it in the bore after release", metrics)


def yaw_of(direction: np.ndarray) -> float:
    return math.atan2(direction[1], direction[0])


class ShuntInsertion(Task):
    name = "shunt_insertion"
    arms = (ARM,)
    instruction = (
        "Lift the small shunt from the middle and insert it into the left opening of the large tube. Approach the large "
        "tube from the left. Only lift the tube by 8 millimeters and move horizontally to insert."
    )
    success_criteria = (
        f"After the gripper has released the shunt and the scene has settled for {SETTLE_S:g} s, at least "
        f"{MIN_LENGTH_INSIDE * 1e3:.0f} mm of the shunt's axis lies inside the large tube's bore (past the left "
        f"opening's plane and within the bore radius), and {ARM} no longer holds it."
    )
    criteria = (
        Criterion("length_inside_mm", "shunt length inside the bore", MIN_LENGTH_INSIDE * 1e3, "mm",
                  for_prompt=f"at least {MIN_LENGTH_INSIDE:.3f} m ({MIN_LENGTH_INSIDE * 1e3:.0f} mm) of the shunt must "
                             "lie inside the large tube,"),
        Criterion("held", f"{ARM} no longer holds the shunt", 0.0, at_most=True,
                  for_prompt="and the gripper must have released the shunt (open_gripper) before task_completed()."),
    )
    tags = frozenset({"one-arm", "insertion"})

    def sample_scenario(self, seed: int, variant: str | None = None, perturbations: tuple[dict, ...] = ()) -> Scenario:
        self.resolve_variant(variant)
        return Scenario(self.name, seed, None, sample_shunt_params(seed, PHANTOM_NOMINAL_XY), tuple(perturbations))

    def build(self, scenario: Scenario) -> Workspace:
        shunt, tube = geometries(scenario, PAD_TOP)
        objects = [SceneObject("shunt", "shunt", body=SHUNT_BODY, graspable=True), SceneObject("tube", "tube", body=TUBE_BODY)]
        return build_workspace(scenario, self.arms, [partial(add_shunt, geo=shunt), partial(add_large_tube, geo=tube)], objects)

    def geometries(self, workspace: Workspace) -> tuple[ShuntGeometry, LargeTubeGeometry]:
        return geometries(workspace.scenario, PAD_TOP)

    def check(self, workspace: Workspace) -> CheckResult:
        _, tube = self.geometries(workspace)
        held = workspace.grasped_object(ARM) == "shunt"
        settled = settled_copy(workspace.model, workspace.data, SETTLE_S)
        return check_shunt(ShuntState(workspace.model, settled, tube), held)

    def expert(self, workspace: Workspace) -> None:
        """approach above the middle -> rotate -> descend -> close -> lift 8 mm -> rotate onto the bore axis
        -> move left of the opening -> move horizontally in -> open -> retract."""
        ctl = workspace.controller
        shunt_geo, tube = self.geometries(workspace)
        state = ShuntState(workspace.model, workspace.data, tube)
        middle, axis = state.centre(), state.axis_direction()
        grasp_yaw = yaw_closing_along(np.array([-axis[1], axis[0]]))  # jaws close across the shunt
        ctl.open_jaw(ARM)
        ctl.move_to(ARM, (middle[0], middle[1], middle[2] + 0.012), yaw=grasp_yaw)
        ctl.rotate(ARM, grasp_yaw)
        ctl.move_to(ARM, tuple(middle), yaw=grasp_yaw)
        ctl.close_jaw(ARM)
        lifted_z = middle[2] + LIFT_HEIGHT
        ctl.move_to(ARM, (middle[0], middle[1], lifted_z), yaw=grasp_yaw)
        # Turn the held shunt onto the bore's direction (either end first: it is symmetric).
        turn = -yaw_of(axis)
        turn = (turn + math.pi / 2) % math.pi - math.pi / 2
        insert_yaw = grasp_yaw + turn
        ctl.rotate(ARM, insert_yaw)
        half = shunt_geo.length / 2
        ctl.move_to(ARM, (tube.opening_x - half - APPROACH_GAP, tube.centre[1], lifted_z), yaw=insert_yaw)
        ctl.move_to(ARM, (tube.opening_x - JAW_HALF_WIDTH - JAW_CLEARANCE, tube.centre[1], lifted_z), yaw=insert_yaw)
        ctl.open_jaw(ARM)
        ctl.move_to(ARM, (tube.opening_x - JAW_HALF_WIDTH - JAW_CLEARANCE, tube.centre[1], lifted_z + 0.015), yaw=insert_yaw)
        ctl.hold(SETTLE_S)

    def reference_plan(self, conversation: Conversation) -> str:
        last = conversation.last
        if conversation.last_step != "locate" or "detect_object('tube')" not in last:
            return observe("locate", "shunt", "locate the small shunt and the large tube", extra=["detect_object('tube')"])
        shunts, tubes = parse_detections(last, "shunt"), parse_detections(last, "tube")
        if not shunts or not tubes:
            missing = "shunt" if not shunts else "large tube"
            return give_up(f"the {missing} is not visible to the perception module")
        shunt = min(shunts, key=lambda s: float(np.prod(s.dimensions)))
        tube = max(tubes, key=lambda t: float(np.prod(t.dimensions)))
        axis_yaw = box_axis_yaw(shunt)
        grasp_yaw = half_turn(axis_yaw + math.pi / 2)  # jaws close across the shunt
        insert_yaw = grasp_yaw + half_turn(-axis_yaw)  # turns the shunt's axis onto world x
        grasp = shunt.position - [0, 0, GRASP_DEPTH_M]
        lifted_z = grasp[2] + LIFT_HEIGHT
        tube_low, _ = world_extent(tube)
        opening_x, half = tube_low[0], shunt.dimensions[0] / 2
        return (
            "Step: insert\nPlan: grasp the shunt from the middle, lift it by 8 mm only, turn it onto the tube's axis,\n"
            "approach the large tube's left opening from the left, move horizontally in, release and back off upward.\n\n"
            + code(
                [
                    "open_gripper(0)",
                    f"move_gripper(0, [{fmt(grasp + [0, 0, 0.012])}])",
                    f"rotate_gripper(0, {grasp_yaw:.4f})",
                    f"move_gripper(0, [{fmt(grasp)}])",
                    "close_gripper(0)",
                    f"move_gripper(0, [{fmt([grasp[0], grasp[1], lifted_z])}])",
                    f"rotate_gripper(0, {insert_yaw:.4f})",
                    f"move_gripper(0, [{fmt([opening_x - half - APPROACH_GAP, tube.position[1], lifted_z])}])",
                    f"move_gripper(0, [{fmt([opening_x - PLAN_JAW_CLEARANCE, tube.position[1], lifted_z])}])",
                    "open_gripper(0)",
                    f"move_gripper(0, [{fmt([opening_x - PLAN_JAW_CLEARANCE, tube.position[1], lifted_z + 0.015])}])",
                    "task_completed()",
                ]
            )
        )
