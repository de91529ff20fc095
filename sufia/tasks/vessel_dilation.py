"""vessel_dilation: grasp the rim of an upright, clamped vessel phantom and pull it open.

The phantom (sufia/sim/vessel.py) is a ring of spring-loaded staves held by two clamps on its
right side; PSM1 grasps the leftmost stave 15 mm below "the left point" and pulls it 5 mm to
the left (-x, outward, "backward to the left"), which dilates the opening against the staves'
springs.  The left point is the top of the vessel's leftmost wall: x of the wall's leftmost
stave, y of the vessel's axis, z of the rim top (VesselState.left_point).  The jaws must be
turned to close along x (yaw 0) to pinch that wall; the arm starts with them along y.

Scene objects: "vessel" (the whole phantom; one segmentation instance, labelled "vessel"),
"vessel_rim" (the leftmost stave, the part a grasp holds; its pixels belong to "vessel") and
"vessel_clamps" (label "clamp").
"""

from __future__ import annotations

from functools import partial

import numpy as np

from sufia.perception.detections_text import parse_detections
from sufia.sim.phantoms import PHANTOM_NOMINAL_XY, build_workspace, yaw_closing_along
from sufia.sim.scenario import Scenario
from sufia.sim.scene import PAD_TOP, SceneObject
from sufia.sim.types import CheckResult
from sufia.sim.vessel import (
    CLAMPS_BODY,
    VESSEL_BODY,
    VesselGeometry,
    VesselState,
    add_vessel,
    segment_body,
)
from sufia.sim.workspace import Workspace
from sufia.tasks.base import Criterion, Task
from sufia.tasks.plan_text import (
    Conversation,
    code,
    fmt,
    give_up,
    observe,
    world_extent,
)

ARM = "PSM1"
RIM_OBJECT = "vessel_rim"  # the scene object a grasp of the vessel's leftmost wall holds
GRASP_BELOW_LEFT_POINT = 0.015  # the instruction's "15 millimeters below the left point"
PULL_DISTANCE = 0.005  # the instruction's "by 5 millimeters"
MIN_RIM_DISPLACEMENT = 0.004  # success: grasped stave at least this far outward from rest
MIN_WIDTH_INCREASE = 0.004  # success: opening at least this much wider along the pull axis
POSITION_JITTER = 0.008  # +- metres in x and y around the nominal centre
HEIGHT_RANGE = (0.022, 0.028)  # vessel wall height, metres
PLAN_WALL_INSET = 0.00075  # the reference plan centres the jaws half a typical phantom wall inside its outer face


def vessel_geometry(scenario: Scenario, base_z: float) -> VesselGeometry:
    p = scenario.params
    return VesselGeometry(centre=(p["centre"][0], p["centre"][1]), base_z=base_z, height=p["height"])


def sample_vessel_params(seed: int, nominal_xy: tuple[float, float]) -> dict:
    rng = np.random.default_rng(seed)
    dx, dy = rng.uniform(-POSITION_JITTER, POSITION_JITTER, size=2)
    height = rng.uniform(*HEIGHT_RANGE)
    return {"centre": [round(nominal_xy[0] + dx, 6), round(nominal_xy[1] + dy, 6)], "height": round(float(height), 6)}


def check_vessel(state: VesselState, held_by_arm: bool) -> CheckResult:
    """The documented success test on a measured end state (see VesselDilation.success_criteria)."""
    geo = state.geo
    rim = float(state.radial_displacements()[geo.leftmost_segment])
    width_gain = state.opening_width_x() - state.rest_opening_width_x()
    area_gain = state.opening_area() / state.rest_opening_area() - 1.0
    metrics = {
        "rim_displacement_mm": round(rim * 1e3, 3),
        "width_increase_mm": round(width_gain * 1e3, 3),
        "area_increase_pct": round(area_gain * 100, 2),
        "held": float(held_by_arm),
    }
    if rim < MIN_RIM_DISPLACEMENT:
        return CheckResult(False, f"vessel not stretched: rim moved {rim * 1e3:.2f} mm outward (< {MIN_RIM_DISPLACEMENT * 1e3:.0f} mm)", metrics)
    if width_gain < MIN_WIDTH_INCREASE:
        return CheckResult(False, f"opening widened only {width_gain * 1e3:.2f} mm (< {MIN_WIDTH_INCREASE * 1e3:.0f} mm)", metrics)
    if not held_by_arm:
        return CheckResult(False, f"vessel rim not held by {ARM} at the end", metrics)
    return CheckResult(True, f"vessel dilated: rim {rim * 1e3:.2f} mm outward, opening {width_gain * 1e3:.2f} mm wider, held", metrics)


class VesselDilation(Task):
    name = "vessel_dilation"
    arms = (ARM,)
    instruction = (
        "Grasp the vessel from its leftmost side with robot 0 and pull it backward to the left by 5 millimeters while "
        "holding on to it to dilate. When grasping the vessel, grasp it 15 millimeters below the left point."
    )
    success_criteria = (
        f"Fully dilated at the end of the trial: the grasped leftmost rim point is displaced at least "
        f"{MIN_RIM_DISPLACEMENT * 1e3:.0f} mm outward from its rest radius, the opening's width along the pull axis "
        f"(world x) has grown by at least {MIN_WIDTH_INCREASE * 1e3:.0f} mm, and {ARM} still holds the vessel."
    )
    criteria = (
        Criterion("rim_displacement_mm", "grasped rim point moved outward", MIN_RIM_DISPLACEMENT * 1e3, "mm"),
        Criterion("width_increase_mm", "opening wider along the pull axis", MIN_WIDTH_INCREASE * 1e3, "mm"),
        Criterion("held", f"{ARM} still holds the vessel", 1.0),
    )  # the instruction states all three (pull by 5 mm while holding on)
    tags = frozenset({"deformable", "one-arm"})

    def sample_scenario(self, seed: int, variant: str | None = None, perturbations: tuple[dict, ...] = ()) -> Scenario:
        self.resolve_variant(variant)
        return Scenario(self.name, seed, None, sample_vessel_params(seed, PHANTOM_NOMINAL_XY), tuple(perturbations))

    def build(self, scenario: Scenario) -> Workspace:
        geo = vessel_geometry(scenario, PAD_TOP)
        objects = [
            # The graspable rim point is the leftmost stave (a grasp weld needs one body). It is
            # listed before the whole vessel, which re-labels its pixels, so the camera shows one
            # "vessel" instance and hiding "vessel" hides all of it.
            SceneObject(RIM_OBJECT, "vessel", body=segment_body(geo.leftmost_segment), graspable=True),
            SceneObject("vessel", "vessel", body=VESSEL_BODY),
            SceneObject("vessel_clamps", "clamp", body=CLAMPS_BODY),
        ]
        return build_workspace(scenario, self.arms, [partial(add_vessel, geo=geo)], objects)

    def state(self, workspace: Workspace) -> VesselState:
        return VesselState(workspace.model, workspace.data, vessel_geometry(workspace.scenario, PAD_TOP))

    def check(self, workspace: Workspace) -> CheckResult:
        return check_vessel(self.state(workspace), workspace.grasped_object(ARM) == RIM_OBJECT)

    def expert(self, workspace: Workspace) -> None:
        """approach above the left point -> rotate -> descend 15 mm below it -> close -> pull 5 mm left -> hold."""
        ctl = workspace.controller
        left = self.state(workspace).left_point()
        grasp = left - np.array([0.0, 0.0, GRASP_BELOW_LEFT_POINT])
        yaw = yaw_closing_along(np.array([1.0, 0.0]))  # the jaws close across the wall, i.e. along x
        ctl.open_jaw(ARM)
        ctl.move_to(ARM, (grasp[0], grasp[1], left[2] + 0.012), yaw=yaw)
        ctl.rotate(ARM, yaw)
        ctl.move_to(ARM, tuple(grasp), yaw=yaw)
        ctl.close_jaw(ARM)
        ctl.move_to(ARM, (grasp[0] - PULL_DISTANCE, grasp[1], grasp[2]), yaw=yaw)
        ctl.hold(0.5)

    def reference_plan(self, conversation: Conversation) -> str:
        last = conversation.last
        if conversation.last_step != "locate" or "detect_object('vessel')" not in last:
            return observe("locate", "vessel", "locate the vessel phantom to find its leftmost point")
        vessels = parse_detections(last, "vessel")
        if not vessels:
            return give_up("the vessel is not visible to the perception module")
        vessel = max(vessels, key=lambda v: float(np.prod(v.dimensions)))
        low, high = world_extent(vessel)
        left_point = np.array([low[0] + PLAN_WALL_INSET, vessel.position[1], high[2]])
        grasp = left_point - [0, 0, GRASP_BELOW_LEFT_POINT]
        above = np.array([grasp[0], grasp[1], left_point[2] + 0.012])
        pulled = grasp - [PULL_DISTANCE, 0, 0]
        return (
            "Step: dilate\nPlan: the vessel stands upright, held by the clamps, so no lifting. Robot 0 turns its jaws to\n"
            "close across the wall (along x), comes down over the leftmost point of the rim, descends 15 mm below it,\n"
            "closes, and pulls 5 mm to the left while holding on.\n\n"
            + code(
                [
                    "open_gripper(0)",
                    f"move_gripper(0, [{fmt(above)}])",
                    "rotate_gripper(0, 0.0)",
                    f"move_gripper(0, [{fmt(grasp)}])",
                    "close_gripper(0)",
                    f"move_gripper(0, [{fmt(pulled)}])",
                    "task_completed()",
                ]
            )
        )
