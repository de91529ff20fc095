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

from sufia.sim.palette import PALETTE
from sufia.sim.scene import OBJECT_CONAFFINITY, OBJECT_CONTYPE
from sufia.sim.spec_values import stable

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


def add_vessel(spec: mujoco.MjSpec, geo: VesselGeometry) -> None:
    """Add the phantom and its clamps to ``spec``: the staves on their springs, the hoop tendons
    between neighbours, and the contact exclusions between overlapping staves."""
    n = geo.n_segments
    chord = 2.0 * geo.radius * math.sin(math.pi / n)
    # Staves 15% wider than their chord overlap their neighbours (whose contacts are excluded),
    # so the wall is closed: jaws can only pinch it across its thickness, not edge-on.
    half = stable((geo.wall_thickness / 2, 1.15 * chord / 2, geo.height / 2))
    colour = stable(VESSEL_RGBA)
    centre = stable((geo.centre[0], geo.centre[1], geo.base_z))
    vessel = spec.worldbody.add_body(name=VESSEL_BODY, pos=centre)
    for i in range(n):
        a = geo.segment_angle(i)
        pos = stable((geo.radius * math.cos(a), geo.radius * math.sin(a), geo.clearance + geo.height / 2))
        quat = stable((math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)))
        clamped = i in geo.clamp_segments
        stave = vessel.add_body(name=segment_body(i), pos=pos, quat=quat, gravcomp=0.0 if clamped else 1.0)
        if not clamped:
            limits = {"radial": (-0.004, 0.015), "tangential": (-0.006, 0.006), "vertical": (-0.0002, 0.01)}
            stiffness = {"radial": geo.radial_stiffness, "tangential": geo.tangential_stiffness, "vertical": geo.vertical_stiffness}
            for joint, axis in zip(segment_joints(i), ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])):
                kind = joint.rsplit("_", 1)[1]
                stave.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, stiffness=stiffness[kind],
                                range=list(limits[kind]), damping=geo.damping, springref=0.0,
                                limited=mujoco.mjtLimited.mjLIMITED_TRUE)
        stave.add_geom(name=f"vessel_seg{i}_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=half, rgba=colour, mass=geo.stave_mass,
                       friction=[1.5, 0.02, 0.002], contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY)
        site = stave.add_site(name=f"vessel_seg{i}_site", rgba=colour)
        site.size = [0.0004, *list(site.size)[1:]]
    clamps = spec.worldbody.add_body(name=CLAMPS_BODY, pos=centre)
    for i in geo.clamp_segments:
        _add_clamp(clamps, i, geo)
    for i in range(n):
        hoop = spec.add_tendon(name=f"vessel_hoop{i}", stiffness=geo.hoop_stiffness, springlength=stable((chord, chord)),
                               damping=0.05, width=0.0003, rgba=colour)
        hoop.wrap_site(f"vessel_seg{i}_site")
        hoop.wrap_site(f"vessel_seg{(i + 1) % n}_site")
    # Neighbouring staves overlap by design (a closed wall); their contacts would jam the ring.
    for i in range(n):
        spec.add_exclude(bodyname1=segment_body(i), bodyname2=segment_body((i + 1) % n))


def _add_clamp(clamps: mujoco.MjsBody, index: int, geo: VesselGeometry) -> None:
    """A spring clamp gripping stave ``index`` from outside, on a post standing on the surface
    (visual only: the clamped staves are fixed to the world)."""
    t = geo.wall_thickness
    a = geo.segment_angle(index)
    frame = clamps.add_frame(pos=stable((geo.radius * math.cos(a), geo.radius * math.sin(a), geo.clearance + geo.height / 2)),
                             quat=stable((math.cos(a / 2), 0, 0, math.sin(a / 2))))
    parts = {
        "jaw": ((t / 2 + 0.0015, 0, 0.004), (0.0015, 0.003, 0.004)),
        "spring": ((t / 2 + 0.004, 0, 0.004), (0.001, 0.0015, 0.0025)),
        "post": ((t / 2 + 0.0055, 0, -geo.height / 4), (0.0012, 0.0012, geo.height / 4 + 0.004)),
    }
    for part, (pos, size) in parts.items():
        frame.add_geom(name=f"vessel_clamp{index}_{part}", type=mujoco.mjtGeom.mjGEOM_BOX, rgba=stable(CLAMP_RGBA),
                       contype=0, conaffinity=0, mass=0.001, pos=stable(pos), size=stable(size))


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
