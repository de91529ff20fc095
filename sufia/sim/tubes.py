"""The shunt (a small blue tube lying on the pad) and the large light-green tube phantom.

The large tube lies horizontally with its axis along world x; its wall is a ring of box geoms,
so the bore is really open and the shunt can slide in from the left end (the end at smaller x).
It is fixed to the world (a phantom taped to the pad).  The shunt is a free rigid body; its
radius and the tube's axis height are chosen so that lifting the lying shunt by 8 mm (the
paper's instruction) puts it on the bore axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sufia.sim.palette import PALETTE
from sufia.sim.scene import OBJECT_CONAFFINITY, OBJECT_CONTYPE
from sufia.sim.spec_values import stable

SHUNT_RGBA = PALETTE["shunt"]  # blue
TUBE_RGBA = PALETTE["tube"]  # light green
SHUNT_BODY = "shunt"
TUBE_BODY = "large_tube"
LIFT_HEIGHT = 0.008  # the instruction's lift; the tube axis sits this far above the lying shunt


@dataclass(frozen=True)
class ShuntGeometry:
    position: tuple[float, float]  # centre x, y on the surface
    yaw: float  # angle of the shunt axis from world x, radians
    base_z: float
    radius: float = 0.0015
    length: float = 0.030
    mass: float = 0.002

    @property
    def rest_centre_z(self) -> float:
        return self.base_z + self.radius


@dataclass(frozen=True)
class LargeTubeGeometry:
    centre: tuple[float, float]  # centre of the tube's axis, x, y
    base_z: float
    axis_height: float  # axis height above base_z
    bore_radius: float = 0.0065
    wall_thickness: float = 0.0025
    length: float = 0.040
    n_wall: int = 16

    @property
    def axis_z(self) -> float:
        return self.base_z + self.axis_height

    @property
    def opening_x(self) -> float:
        """x of the left opening's plane."""
        return self.centre[0] - self.length / 2

    @property
    def outer_radius(self) -> float:
        return self.bore_radius + self.wall_thickness


def tube_for_shunt(centre: tuple[float, float], shunt: ShuntGeometry) -> LargeTubeGeometry:
    """A large tube whose bore axis is LIFT_HEIGHT above the lying shunt's axis."""
    return LargeTubeGeometry(centre=centre, base_z=shunt.base_z, axis_height=shunt.radius + LIFT_HEIGHT)


def add_shunt(spec: mujoco.MjSpec, geo: ShuntGeometry) -> None:
    """Add the shunt to ``spec``: a free cylinder lying on the surface, with a site at each end."""
    h = geo.length / 2
    colour = stable(SHUNT_RGBA)
    body = spec.worldbody.add_body(name=SHUNT_BODY, pos=stable((geo.position[0], geo.position[1], geo.rest_centre_z)),
                                   quat=stable((math.cos(geo.yaw / 2), 0.0, 0.0, math.sin(geo.yaw / 2))))
    body.add_freejoint(name="shunt_free")
    body.add_geom(name="shunt_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER, fromto=stable((-h, 0, 0, h, 0, 0)),
                  size=[*stable((geo.radius,)), 0.0, 0.0], rgba=colour, mass=geo.mass, friction=[1.2, 0.02, 0.002], condim=4,
                  contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY)
    for name, x in (("shunt_end_a", -h), ("shunt_end_b", h)):
        site = body.add_site(name=name, pos=stable((x, 0, 0)), rgba=colour)
        site.size = [0.0003, *list(site.size)[1:]]


def add_large_tube(spec: mujoco.MjSpec, geo: LargeTubeGeometry) -> None:
    """Add the large tube to ``spec``: a ring of wall boxes along world x, carried by two saddles."""
    mid = geo.bore_radius + geo.wall_thickness / 2
    # Each wall box is a little wider than its chord so the ring has no cracks.
    half_width = 1.15 * mid * math.tan(math.pi / geo.n_wall)
    colour = stable(TUBE_RGBA)
    body = spec.worldbody.add_body(name=TUBE_BODY, pos=stable((geo.centre[0], geo.centre[1], geo.axis_z)))
    for k in range(geo.n_wall):
        a = 2 * math.pi * (k + 0.5) / geo.n_wall  # angle about the tube axis (x), 0 = +y
        # rotated about x so the box's local z (its thickness) points radially
        body.add_geom(name=f"large_tube_wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=stable((0.0, mid * math.cos(a), mid * math.sin(a))),
                      quat=stable((math.cos((a - math.pi / 2) / 2), math.sin((a - math.pi / 2) / 2), 0.0, 0.0)),
                      size=stable((geo.length / 2, half_width, geo.wall_thickness / 2)), rgba=colour, friction=[1.0, 0.02, 0.002],
                      contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY)
    # Two saddles carry the tube off the pad (its axis must sit LIFT_HEIGHT above the lying shunt).
    saddle_h = max(geo.axis_height - geo.outer_radius, 0.0) / 2 + 0.002
    for index, x in enumerate((-0.3 * geo.length, 0.3 * geo.length)):
        body.add_geom(name=f"large_tube_saddle{index}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=stable((x, 0, -geo.axis_height + saddle_h)),
                      size=stable((0.003, 0.5 * geo.outer_radius, saddle_h)), rgba=colour,
                      contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY)


class ShuntState:
    """Ground-truth measurements of the shunt relative to the large tube's bore."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, tube: LargeTubeGeometry):
        self.data, self.tube = data, tube
        self._body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, SHUNT_BODY)
        self._ends = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n) for n in ("shunt_end_a", "shunt_end_b")]
        if self._body < 0 or min(self._ends) < 0:
            raise ValueError("model has no shunt (body 'shunt' with sites shunt_end_a/b)")

    def centre(self) -> np.ndarray:
        return self.data.xpos[self._body].copy()

    def axis_direction(self) -> np.ndarray:
        """Unit vector from end a to end b."""
        a, b = (self.data.site_xpos[i] for i in self._ends)
        return (b - a) / np.linalg.norm(b - a)

    def leading_end(self) -> np.ndarray:
        """The end furthest into the tube (largest x)."""
        a, b = (self.data.site_xpos[i].copy() for i in self._ends)
        return a if a[0] > b[0] else b

    def depth_past_opening(self, point: np.ndarray) -> float:
        return float(point[0] - self.tube.opening_x)

    def distance_from_axis(self, point: np.ndarray) -> float:
        return float(math.hypot(point[1] - self.tube.centre[1], point[2] - self.tube.axis_z))

    def length_inside(self) -> float:
        """Length of the shunt's axis inside the bore (past the left opening, before the right
        one, within the bore radius), metres; sampled every 0.05 mm along the axis."""
        a, b = (self.data.site_xpos[i].copy() for i in self._ends)
        length = float(np.linalg.norm(b - a))
        t = np.linspace(0.0, 1.0, max(2, int(length / 5e-5) + 1))
        points = a + t[:, None] * (b - a)
        depth = points[:, 0] - self.tube.opening_x
        radial = np.hypot(points[:, 1] - self.tube.centre[1], points[:, 2] - self.tube.axis_z)
        inside = (depth >= 0.0) & (depth <= self.tube.length) & (radial <= self.tube.bore_radius)
        return length * float(inside.mean())
