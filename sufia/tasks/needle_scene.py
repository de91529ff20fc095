"""What the two needle tasks share: the scenario's needle pose, the workspace with one needle,
ground-truth needle geometry in the world, and the expert's grasp targets."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import partial

import numpy as np

from sufia.sim.scenario import Scenario
from sufia.sim.scene import PAD_TOP, SceneObject, build_scene
from sufia.sim.workspace import Workspace
from sufia.tasks.needles import NeedleSpec, needle_spec

NEEDLE = "needle"
POSITION_NOISE = 0.03  # +/- metres in x and y around the nominal point (ORBIT-Surgical's noise)
GRASP_DEPTH = 0.001  # jaw tips this far below the wire centre, so the wire sits inside the jaws
APPROACH_HEIGHT = 0.02  # above the grasp point before descending
DESCENT_SPEED = 0.015  # m/s for the last, careful centimetres


def sample_needle_params(seed: int, nominal: Sequence[float]) -> dict:
    rng = np.random.default_rng(seed)
    offset = rng.uniform(-POSITION_NOISE, POSITION_NOISE, size=2)
    yaw = rng.uniform(-math.pi, math.pi)
    return {
        "needle_position": [float(nominal[0] + offset[0]), float(nominal[1] + offset[1])],
        "needle_yaw": float(yaw),
        "nominal_position": [float(nominal[0]), float(nominal[1])],
    }


def build_needle_workspace(
    scenario: Scenario, arms: tuple[str, ...], home: Mapping[str, tuple[float, float, float, float]]
) -> Workspace:
    spec = needle_spec(scenario.variant)
    x, y = scenario.params["needle_position"]
    needle = partial(spec.add_to, name=NEEDLE, position=(x, y, PAD_TOP + spec.wire_radius), yaw=scenario.params["needle_yaw"])
    scene = build_scene(arms, [SceneObject(NEEDLE, "needle", body=NEEDLE, graspable=True)], builders=[needle])
    return Workspace(scene, scenario, home)


def needle_world_points(workspace: Workspace, spec: NeedleSpec) -> np.ndarray:
    pose = workspace.object_pose(NEEDLE)
    rotation = workspace.object_rotation(NEEDLE)
    return pose.position + spec.points @ rotation.T


def needle_lowest_point(workspace: Workspace, spec: NeedleSpec) -> float:
    """Height above the table of the lowest point of the needle's surface, metres."""
    return float(needle_world_points(workspace, spec)[:, 2].min() - spec.wire_radius)


def grasp_target(workspace: Workspace, spec: NeedleSpec, fraction: float) -> tuple[np.ndarray, float]:
    """World point on the wire at ``fraction`` of its length and the jaw yaw that closes across it."""
    local_point, local_tangent = spec.point_at(fraction)
    pose = workspace.object_pose(NEEDLE)
    rotation = workspace.object_rotation(NEEDLE)
    point = pose.position + rotation @ local_point
    tangent = rotation @ local_tangent
    return point, math.atan2(tangent[1], tangent[0]) + math.pi / 2


def pick(workspace: Workspace, arm: str, point: np.ndarray, yaw: float) -> None:
    """Expert grasp: above the point, descend, close."""
    c = workspace.controller
    above = (point[0], point[1], point[2] + APPROACH_HEIGHT)
    c.open_jaw(arm)
    c.move_to(arm, above, yaw)
    c.move_to(arm, (point[0], point[1], point[2] - GRASP_DEPTH), speed=DESCENT_SPEED)
    c.close_jaw(arm)
