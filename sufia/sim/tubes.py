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

from sufia.sim.mjcf_pieces import MjcfPiece, fmt
from sufia.sim.palette import PALETTE
from sufia.sim.scene import OBJECT_COLLISION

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


def shunt_piece(geo: ShuntGeometry) -> MjcfPiece:
    h = geo.length / 2
    quat = (math.cos(geo.yaw / 2), 0.0, 0.0, math.sin(geo.yaw / 2))
    body = (
        f'<body name="{SHUNT_BODY}" pos="{fmt(geo.position[0], geo.position[1], geo.rest_centre_z)}" quat="{fmt(*quat)}">'
        f'<freejoint name="shunt_free"/>'
        f'<geom name="shunt_geom" type="cylinder" fromto="{fmt(-h, 0, 0, h, 0, 0)}" size="{fmt(geo.radius)}"'
        f' rgba="{fmt(*SHUNT_RGBA)}" mass="{geo.mass}" friction="1.2 0.02 0.002" condim="4" {OBJECT_COLLISION}/>'
        f'<site name="shunt_end_a" pos="{fmt(-h, 0, 0)}" size="0.0003" rgba="{fmt(*SHUNT_RGBA)}"/>'
        f'<site name="shunt_end_b" pos="{fmt(h, 0, 0)}" size="0.0003" rgba="{fmt(*SHUNT_RGBA)}"/>'
        "</body>"
    )
    return MjcfPiece({"worldbody": body})


def large_tube_piece(geo: LargeTubeGeometry) -> MjcfPiece:
    mid = geo.bore_radius + geo.wall_thickness / 2
    # Each wall box is a little wider than its chord so the ring has no cracks.
    half_width = 1.15 * mid * math.tan(math.pi / geo.n_wall)
    rgba = fmt(*TUBE_RGBA)
    walls = []
    for k in range(geo.n_wall):
        a = 2 * math.pi * (k + 0.5) / geo.n_wall  # angle about the tube axis (x), 0 = +y
        pos = (0.0, mid * math.cos(a), mid * math.sin(a))
        # rotate about x so the box's local z (its thickness) points radially
        quat = (math.cos((a - math.pi / 2) / 2), math.sin((a - math.pi / 2) / 2), 0.0, 0.0)
        walls.append(
            f'<geom name="large_tube_wall{k}" type="box" pos="{fmt(*pos)}" quat="{fmt(*quat)}"'
            f' size="{fmt(geo.length / 2, half_width, geo.wall_thickness / 2)}" rgba="{rgba}" friction="1 0.02 0.002" {OBJECT_COLLISION}/>'
        )
    # Two saddles carry the tube off the pad (its axis must sit LIFT_HEIGHT above the lying shunt).
    saddle_h = max(geo.axis_height - geo.outer_radius, 0.0) / 2 + 0.002
    saddles = "".join(
        f'<geom name="large_tube_saddle{s}" type="box" pos="{fmt(x, 0, -geo.axis_height + saddle_h)}"'
        f' size="{fmt(0.003, 0.5 * geo.outer_radius, saddle_h)}" rgba="{rgba}" {OBJECT_COLLISION}/>'
        for s, x in enumerate((-0.3 * geo.length, 0.3 * geo.length))
    )
    body = (
        f'<body name="{TUBE_BODY}" pos="{fmt(geo.centre[0], geo.centre[1], geo.axis_z)}">' + "".join(walls) + saddles + "</body>"
    )
    return MjcfPiece({"worldbody": body})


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
