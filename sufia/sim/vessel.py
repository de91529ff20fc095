"""Soft vessel phantom: an upright yellow tube held by two spring clamps, which dilates when pulled.

Model (chosen over a 2-D flex, which DESIGN.md measured at ~0.5x real time): the tube wall is a
ring of ``n_segments`` rigid vertical staves.  Each free stave sits on three slide joints in its
own frame (radial, tangential, vertical) with a spring to its rest place, so the opening really
stretches against a restoring force and springs back when released; neighbouring staves are
coupled by spatial tendons with stiffness (hoop tension), so pulling one stave outward drags its
neighbours along and the opening deforms as a whole.  Two staves on the right side are held
rigidly by the spring clamps.  Stave 0 faces +x; stave ``n/2`` is the leftmost one (facing -x),
which the vessel_dilation task grasps.

Each stave is 15% wider than its share of the circumference, so neighbours overlap and the wall
is closed: the jaws can pinch it only across its thickness (turned so they close radially), as
on a real tube.  Contacts between neighbouring staves are excluded (they overlap by design),
non-neighbours never meet, and the wall stands a fraction of a millimetre above ``base_z`` so it
does not rub on the pad; the jaws (and any object) collide with it.  Only the leftmost stave is
graspable by the sim's weld grasp (see sufia/tasks/vessel_dilation.py).  The wall's weight is
gravity-compensated: it stands for the rim of a tube whose lower part carries it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sufia.sim.mjcf_pieces import MjcfPiece, fmt
from sufia.sim.palette import PALETTE
from sufia.sim.scene import OBJECT_COLLISION

VESSEL_RGBA = PALETTE["vessel"]  # yellow
CLAMP_RGBA = (0.42, 0.30, 0.16, 1.0)  # bronze-brown spring clamps, distinct from every other class
VESSEL_BODY = "vessel"
CLAMPS_BODY = "vessel_clamps"


@dataclass(frozen=True)
class VesselGeometry:
    """Where the phantom stands and how soft it is (SI units)."""

    centre: tuple[float, float]
    base_z: float  # surface the vessel stands on
    radius: float = 0.008
    height: float = 0.025
    wall_thickness: float = 0.0015
    n_segments: int = 12
    clamp_segments: tuple[int, ...] = (2, 10)  # +-60 degrees from +x: the two clamped points
    stave_mass: float = 0.002
    radial_stiffness: float = 15.0  # N/m per stave, towards the rest radius
    tangential_stiffness: float = 30.0
    vertical_stiffness: float = 200.0
    hoop_stiffness: float = 25.0  # N/m per neighbour tendon
    clearance: float = 0.0003  # gap under the wall so it does not rub on the surface
    damping: float = 0.3  # N s/m on every slide joint (about critical for the stave mass)

    @property
    def leftmost_segment(self) -> int:
        return self.n_segments // 2

    @property
    def top_z(self) -> float:
        return self.base_z + self.clearance + self.height

    def segment_angle(self, index: int) -> float:
        return 2.0 * math.pi * index / self.n_segments

    def rest_point(self, index: int) -> np.ndarray:
        """Centre of stave ``index`` (mid-wall, mid-height) at rest, world frame."""
        a = self.segment_angle(index)
        return np.array(
            [self.centre[0] + self.radius * math.cos(a), self.centre[1] + self.radius * math.sin(a), self.base_z + self.clearance + self.height / 2]
        )


def segment_body(index: int) -> str:
    return f"vessel_seg{index}"


def segment_joints(index: int) -> tuple[str, str, str]:
    return (f"vessel_seg{index}_radial", f"vessel_seg{index}_tangential", f"vessel_seg{index}_vertical")


def vessel_piece(geo: VesselGeometry) -> MjcfPiece:
    """MJCF for the phantom and its clamps, to merge into a scene."""
    n = geo.n_segments
    chord = 2.0 * geo.radius * math.sin(math.pi / n)
    # Staves 15% wider than their chord overlap their neighbours (whose contacts are excluded),
    # so the wall is closed: jaws can only pinch it across its thickness, not edge-on.
    half = (geo.wall_thickness / 2, 1.15 * chord / 2, geo.height / 2)
    rgba = fmt(*VESSEL_RGBA)
    bodies = []
    for i in range(n):
        a = geo.segment_angle(i)
        pos = (geo.radius * math.cos(a), geo.radius * math.sin(a), geo.clearance + geo.height / 2)
        quat = (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))
        geom = (
            f'<geom name="vessel_seg{i}_geom" type="box" size="{fmt(*half)}" rgba="{rgba}" mass="{geo.stave_mass}"'
            f' friction="1.5 0.02 0.002" {OBJECT_COLLISION}/>'
        )
        site = f'<site name="vessel_seg{i}_site" size="0.0004" rgba="{rgba}"/>'
        if i in geo.clamp_segments:
            bodies.append(f'<body name="{segment_body(i)}" pos="{fmt(*pos)}" quat="{fmt(*quat)}">{geom}{site}</body>')
            continue
        radial, tangential, vertical = segment_joints(i)
        joint_common = f'type="slide" damping="{geo.damping}" springref="0" limited="true"'
        joints = (
            f'<joint name="{radial}" axis="1 0 0" stiffness="{geo.radial_stiffness}" range="-0.004 0.015" {joint_common}/>'
            f'<joint name="{tangential}" axis="0 1 0" stiffness="{geo.tangential_stiffness}" range="-0.006 0.006" {joint_common}/>'
            f'<joint name="{vertical}" axis="0 0 1" stiffness="{geo.vertical_stiffness}" range="-0.0002 0.01" {joint_common}/>'
        )
        bodies.append(
            f'<body name="{segment_body(i)}" pos="{fmt(*pos)}" quat="{fmt(*quat)}" gravcomp="1">{joints}{geom}{site}</body>'
        )
    centre = fmt(geo.centre[0], geo.centre[1], geo.base_z)
    worldbody = (
        f'<body name="{VESSEL_BODY}" pos="{centre}">' + "".join(bodies) + "</body>"
        f'<body name="{CLAMPS_BODY}" pos="{centre}">' + "".join(_clamp_geoms(i, geo) for i in geo.clamp_segments) + "</body>"
    )
    tendons = "".join(
        f'<spatial name="vessel_hoop{i}" stiffness="{geo.hoop_stiffness}" springlength="{fmt(chord)}" damping="0.05"'
        f' width="0.0003" rgba="{rgba}"><site site="vessel_seg{i}_site"/><site site="vessel_seg{(i + 1) % n}_site"/></spatial>'
        for i in range(n)
    )
    # Neighbouring staves overlap by design (a closed wall); their contacts would jam the ring.
    excludes = "".join(
        f'<exclude body1="{segment_body(i)}" body2="{segment_body((i + 1) % n)}"/>' for i in range(n)
    )
    return MjcfPiece({"worldbody": worldbody, "tendon": tendons, "contact": excludes})


def _clamp_geoms(index: int, geo: VesselGeometry) -> str:
    """A spring clamp gripping stave ``index`` from outside, on a post standing on the surface
    (visual only: the clamped staves are fixed to the world)."""
    t = geo.wall_thickness
    a = geo.segment_angle(index)
    jaw = f'type="box" rgba="{fmt(*CLAMP_RGBA)}" contype="0" conaffinity="0" mass="0.001"'
    frame = f'<frame pos="{fmt(geo.radius * math.cos(a), geo.radius * math.sin(a), geo.clearance + geo.height / 2)}" quat="{fmt(math.cos(a / 2), 0, 0, math.sin(a / 2))}">'
    return frame + (
        f'<geom name="vessel_clamp{index}_jaw" {jaw} pos="{fmt(t / 2 + 0.0015, 0, 0.004)}" size="{fmt(0.0015, 0.003, 0.004)}"/>'
        f'<geom name="vessel_clamp{index}_spring" {jaw} pos="{fmt(t / 2 + 0.004, 0, 0.004)}" size="{fmt(0.001, 0.0015, 0.0025)}"/>'
        f'<geom name="vessel_clamp{index}_post" {jaw} pos="{fmt(t / 2 + 0.0055, 0, -geo.height / 4)}"'
        f' size="{fmt(0.0012, 0.0012, geo.height / 4 + 0.004)}"/>'
    ) + "</frame>"


class VesselState:
    """Named measurements of the phantom in a compiled model (ground truth, world frame)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, geo: VesselGeometry):
        self.model, self.data, self.geo = model, data, geo
        self._body_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, segment_body(i)) for i in range(geo.n_segments)]
        if min(self._body_ids) < 0:
            raise ValueError("model has no vessel phantom (bodies vessel_seg*)")
        self._rest = np.array([geo.rest_point(i) for i in range(geo.n_segments)])

    def segment_positions(self) -> np.ndarray:
        """(n, 3) current centres of the staves."""
        return np.array([self.data.xpos[b] for b in self._body_ids])

    def radial_displacements(self) -> np.ndarray:
        """(n,) outward displacement of each stave from its rest radius, metres (positive = dilated)."""
        centre = np.asarray(self.geo.centre)
        radii = np.linalg.norm(self.segment_positions()[:, :2] - centre, axis=1)
        return radii - self.geo.radius

    def opening_area(self) -> float:
        """Area of the polygon through the stave centres, m^2 (shoelace formula)."""
        xy = self.segment_positions()[:, :2]
        x, y = xy[:, 0], xy[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    def rest_opening_area(self) -> float:
        n, r = self.geo.n_segments, self.geo.radius
        return 0.5 * n * r * r * math.sin(2 * math.pi / n)

    def opening_width_x(self) -> float:
        """Extent of the opening along the pull axis (world x), metres."""
        x = self.segment_positions()[:, 0]
        return float(x.max() - x.min())

    def rest_opening_width_x(self) -> float:
        x = self._rest[:, 0]
        return float(x.max() - x.min())

    def left_point(self) -> np.ndarray:
        """Top of the leftmost stave's wall: the 'left point' the instruction measures from."""
        p = self.segment_positions()[self.geo.leftmost_segment].copy()
        p[2] += self.geo.height / 2
        return p
