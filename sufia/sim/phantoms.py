"""Glue between the phantom objects (vessel, shunt, large tube) and the sim's workspace.

The phantoms are added to the scene's MjSpec by functions of sufia/sim/vessel.py and
sufia/sim/tubes.py; this module places them in the standard dVRK scene (sufia/sim/scene.py),
declares them as scene objects (segmentation instances, graspable parts) and opens a Workspace
on the result.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sufia.sim.scenario import Scenario
from sufia.sim.scene import SceneObject, SpecBuilder, build_scene
from sufia.sim.workspace import Workspace

# One-arm phantoms sit at the pad centre: inside PSM1's comfortable reach (scene.py: +-50 mm).
PHANTOM_NOMINAL_XY = (0.0, 0.0)
# Each arm starts 45 mm above the pad, beside the phantoms, jaws closing along world y. The
# vessel's leftmost wall runs along y, so a plan must turn the jaws (yaw 0) to pinch it: the
# paper's most common vessel_dilation planning failure is not rotating the gripper.
HOME = {"PSM1": (0.03, 0.0, 0.045, math.pi / 2), "PSM2": (-0.03, 0.0, 0.045, math.pi / 2)}


def yaw_closing_along(direction: np.ndarray) -> float:
    """Gripper yaw whose jaws close along the horizontal ``direction`` (sufia's grasp-yaw convention)."""
    return math.atan2(float(direction[1]), float(direction[0]))


def build_workspace(
    scenario: Scenario, arms: tuple[str, ...], builders: Sequence[SpecBuilder], objects: Sequence[SceneObject]
) -> Workspace:
    """A Workspace with the standard scene plus what ``builders`` add, whose parts ``objects`` declare."""
    scene = build_scene(arms, objects, builders=builders)
    return Workspace(scene, scenario, {arm: HOME[arm] for arm in scene.arms})
