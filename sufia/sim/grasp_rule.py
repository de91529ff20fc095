"""The antipodal grasp rule: whether two closing jaws really hold an object, from their contacts.

A grasp engages (the weld of :mod:`sufia.sim.grasp` switches on) only when, in one simulator
state, all of these hold for the arm's two jaws and one graspable object:

1. **Each jaw touches the object with its inner face.** A contact counts when its point lies on
   the plane of the jaw's inner face (within ``FACE_TOLERANCE``) and within the face's extent,
   rim included. A contact on the tip's end face, the outer face or a side face does not count.
2. **The contact normals lie in the friction cone of the closing axis.** The normal along which
   the jaw pushes the object makes an angle of at most ``atan(FRICTION_COEFFICIENT)`` with the
   jaw's inner-face normal. A wire crossing the jaws obliquely touches the faces at their side
   edges, with normals perpendicular to the wire, and jaw tips landing on an object touch it with
   normals along the jaw, so this is what rejects a grasp turned away from across the object or
   caught on the face's rim: squeezing pushes such an object out instead of holding it.
3. **The object lies between the inner faces and its cross-section fits the jaw opening.** The
   object's thickness along the closing axis through the midpoint of the two contacts (ray-cast
   against the touched geoms) must be at most the jaws' widest mechanical opening at that depth.

Otherwise nothing is grasped: the jaws keep colliding with the object and push it, as closed
jaws do. ``FRICTION_COEFFICIENT`` is the documented jaw-object friction the rule assumes; it is
calibrated against the friction grasp with stiff contacts (``--grasp friction``, see
:mod:`sufia.sim.grasp_friction` and ``bench/grasp_sensitivity.py``).

Versions (``RULE_VERSION``, recorded in trial headers as ``antipodal-weld/<version>``):

- 1: as above; the squeeze was allowed to turn an object only if the faces first met it within
  twice the cone angle (53 degrees), and the slip rule read the jaws' whole actuator force.
- 2: no such limit: jaws closing obliquely on a free needle slide along the wire and turn it
  square (as the stiff-contact friction grasp does from 45 and 60 degrees), and the rule judges
  the contacts once the turning stops; a jaw tip pressing on the object still makes that close a
  push. The slip rule reads the servos' static squeeze (:mod:`sufia.sim.grasp_slip`). Both change
  decisions, so files recorded under version 1 replay with the rule change named first.

The jaws' inner faces are taken from the jaw box geoms' frames (``<arm>_jaw1_geom`` has its
inner face at local -x, ``<arm>_jaw2_geom`` at local +x), so the rule needs no extra model
elements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from sufia.sim.psm import (
    JAW_HALF_LENGTH,
    JAW_HALF_THICKNESS,
    JAW_HALF_WIDTH,
    JAW_LIMITS,
)

RULE_NAME = "antipodal"
RULE_VERSION = 2  # 2: the slip rule reads the jaws' static squeeze (1 read the damped actuator force)
FRICTION_COEFFICIENT = 0.5  # jaw-object Coulomb friction the rule assumes (cone half-angle 26.6 degrees)
CONE_HALF_ANGLE = math.atan(FRICTION_COEFFICIENT)
FACE_TOLERANCE = 0.35e-3  # m: a contact point this close to the inner face's plane is on it (half the jaw's thickness)
TIP_MARGIN = 0.25e-3  # m: contacts closer than this to the jaw's tip are tip contacts
EDGE_TOLERANCE = 0.2e-3  # m: beyond the face's half-width by more than this is a side-face contact
INNER_FACE_SIGN = (-1.0, 1.0)  # jaw1's inner face is its geom's -x face, jaw2's its +x face
JAW_HINGE_OFFSET = 0.0001  # m: the jaw box's inner face stands this far off the hinge plane (psm.py)
RAY_REACH = 0.03  # m: rays for the cross-section start this far out along the closing axis


def max_opening_at(depth: float) -> float:
    """Widest gap between the inner faces, ``depth`` metres along the jaws from their hinge."""
    half = JAW_LIMITS[1] / 2
    return 2.0 * (JAW_HINGE_OFFSET * math.cos(half) + depth * math.sin(half))


@dataclass(frozen=True)
class JawContact:
    """One jaw's best contact with the object, in that jaw's terms."""

    jaw: int  # 0 or 1
    point: np.ndarray  # world
    normal: np.ndarray  # world, the direction the jaw pushes the object
    face_normal: np.ndarray  # world, the jaw's inner-face normal (pointing into the gap)
    angle: float  # rad between normal and face_normal
    where: str  # "inner face", "tip", "outer face", "side face"
    depth: float  # m from the hinge along the jaw
    geom: int  # the object's geom touched

    @property
    def counts(self) -> bool:
        return self.where == "inner face" and self.angle <= CONE_HALF_ANGLE


@dataclass(frozen=True)
class GraspAssessment:
    """The rule's verdict on one arm and one object in one state, with what it measured."""

    engages: bool
    reason: str
    contacts: tuple[JawContact, ...] = ()
    cross_section: float | None = None
    opening: float | None = None
    grasp_point: np.ndarray | None = None
    closing_axis: np.ndarray | None = None
    worst_angle: float | None = None
    detail: dict = field(default_factory=dict)


def classify_contact(jaw: int, point_local: np.ndarray) -> str:
    """Which part of jaw ``jaw``'s box a contact point (in the jaw geom's frame) lies on.

    The inner face includes its rim (the tip edge and side edges): a contact there still squeezes
    the object when its normal is inside the cone, which the cone test checks; one caught on the
    rim with its normal pointing out of the tip or the side fails that test."""
    x, y, z = point_local
    on_inner_plane = abs(x - INNER_FACE_SIGN[jaw] * JAW_HALF_THICKNESS) <= FACE_TOLERANCE
    if on_inner_plane and abs(y) <= JAW_HALF_WIDTH + EDGE_TOLERANCE and z >= -JAW_HALF_LENGTH - EDGE_TOLERANCE:
        return "inner face"
    if z < -JAW_HALF_LENGTH + TIP_MARGIN:
        return "tip"
    if abs(x + INNER_FACE_SIGN[jaw] * JAW_HALF_THICKNESS) <= FACE_TOLERANCE:
        return "outer face"
    return "side face"


def jaw_contact(model, data, jaw: int, jaw_geom: int, contact_index: int) -> JawContact:
    """Describe contact ``contact_index`` (between ``jaw_geom`` and an object geom) from the jaw's side."""
    c = data.contact[contact_index]
    normal = np.array(c.frame[:3])
    # frame[0:3] points from geom1 to geom2: the jaw pushes the object along it when the jaw is geom1.
    other = int(c.geom[1]) if int(c.geom[0]) == jaw_geom else int(c.geom[0])
    if int(c.geom[0]) != jaw_geom:
        normal = -normal
    rotation = data.geom_xmat[jaw_geom].reshape(3, 3)
    local = rotation.T @ (np.array(c.pos) - data.geom_xpos[jaw_geom])
    face_normal = INNER_FACE_SIGN[jaw] * rotation[:, 0]
    angle = math.acos(float(np.clip(normal @ face_normal, -1.0, 1.0)))
    depth = float(JAW_HALF_LENGTH - local[2])  # the geom's centre is JAW_HALF_LENGTH from the hinge
    return JawContact(jaw, np.array(c.pos), normal, face_normal, angle, classify_contact(jaw, local), depth, other)


def _best(contacts: list[JawContact]) -> JawContact:
    """A qualifying contact if there is one, else the one closest to qualifying (for the reason)."""
    order = {"inner face": 0, "side face": 1, "outer face": 2, "tip": 3}
    return min(contacts, key=lambda c: (not c.counts, order[c.where], c.angle))


def cross_section(model, data, geoms: set[int], midpoint: np.ndarray, axis: np.ndarray) -> float | None:
    """The objects' thickness along ``axis`` through ``midpoint``, from rays cast inward from both sides."""
    entry = []
    for sign in (1.0, -1.0):
        start = midpoint + sign * RAY_REACH * axis
        direction = -sign * axis
        hits = []
        for g in geoms:
            distance = mujoco.mju_rayGeom(
                data.geom_xpos[g], data.geom_xmat[g], model.geom_size[g], start, direction, int(model.geom_type[g])
            )
            if distance >= 0:
                hits.append(distance)
        if not hits:
            return None
        entry.append(min(hits))
    return 2 * RAY_REACH - entry[0] - entry[1]


def assess(model, data, jaw_geoms: tuple[np.ndarray, np.ndarray], contacts_by_jaw: list[list[tuple[int, int]]]) -> GraspAssessment:
    """Apply the rule. ``contacts_by_jaw[k]`` lists (contact index, jaw geom id) of jaw k with the object."""
    if not contacts_by_jaw[0] or not contacts_by_jaw[1]:
        return GraspAssessment(False, "the object does not touch both jaws")
    best, reach = [], []
    for jaw in (0, 1):
        described = [jaw_contact(model, data, jaw, geom, index) for index, geom in contacts_by_jaw[jaw]]
        best.append(_best(described))
        # The deepest inner-face contact: where the jaws open widest on what they hold.
        reach.append(max((c.depth for c in described if c.counts), default=best[-1].depth))
    detail = {
        f"jaw{c.jaw + 1}": {"where": c.where, "normal_angle_deg": round(math.degrees(c.angle), 2)} for c in best
    }
    worst = max(c.angle for c in best)
    for c in best:
        if c.where != "inner face":
            return GraspAssessment(False, f"jaw{c.jaw + 1} touches the object with its {c.where}", tuple(best), worst_angle=worst,
                                   detail=detail)
    for c in best:
        if c.angle > CONE_HALF_ANGLE:
            return GraspAssessment(
                False,
                f"jaw{c.jaw + 1}'s contact normal is {math.degrees(c.angle):.1f} deg from the closing axis "
                f"(friction cone {math.degrees(CONE_HALF_ANGLE):.1f} deg)",
                tuple(best),
                worst_angle=worst,
                detail=detail,
            )
    # The closing axis runs from jaw2's inner face to jaw1's (jaw1's face normal points back to jaw2).
    axis = best[1].face_normal - best[0].face_normal
    axis /= np.linalg.norm(axis)
    if float((best[0].point - best[1].point) @ axis) < -FACE_TOLERANCE:
        return GraspAssessment(False, "the object is not between the jaws' inner faces", tuple(best), detail=detail)
    midpoint = (best[0].point + best[1].point) / 2
    thickness = cross_section(model, data, {c.geom for c in best}, midpoint, axis)
    opening = max_opening_at(max(reach))
    if thickness is None or thickness > opening:
        shown = "unknown" if thickness is None else f"{thickness * 1e3:.1f} mm"
        return GraspAssessment(
            False, f"the object's cross-section ({shown}) does not fit the jaw opening ({opening * 1e3:.1f} mm)",
            tuple(best), thickness, opening, detail=detail,
        )
    return GraspAssessment(True, "antipodal: both inner faces on the object within the friction cone", tuple(best),
                           thickness, opening, midpoint, axis, worst, detail)
