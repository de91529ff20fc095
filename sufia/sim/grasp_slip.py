"""When a weld grasp slips: Coulomb's law applied to the grasp's load, every step, deterministically.

A weld holds whatever it is asked to; a pair of jaws holds only what friction at their contacts
can carry. Every 5 ms (``sufia.sim.grasp.SLIP_CHECK_STEPS``) while an arm holds an object that touches nothing but that arm's jaws
(lifted, or pulled clear: an object still resting on the pad is carried by the pad), the rule
reads from the simulator:

- the grip ``N``: the squeeze of the two jaw servos (their static torques, the position term
  ``kp (q - q_cmd)`` without the damping term, over the distance from the jaws' hinge to the
  grasp), which contact forces at the jaw rims measure only intermittently. The damping term is
  left out because, with soft contacts, a closing jaw runs on into the object for a few
  milliseconds after the weld engages; while it decelerates, damping cancels (even reverses) the
  servo's force although a rigid jaw would be at rest and squeezing fully. Rule version 1 read the
  whole actuator force and so let thin or long needles (N4, N5) slip at 15 degrees of yaw error
  in the first milliseconds of the lift, with a "grip" of 0.14-0.28 N instead of the 2.3 N the
  settled jaws apply;
- the load: the force the grasp (weld and jaw contacts together) exerts on the object, less its
  component along the closing axis, which the jaw faces take directly. It is the object's weight,
  the lift's acceleration and anything pulling on it (the vessel's springs);
- the moment: the object's weight about the closing axis through the grasp point (a grasp far
  from the centre of mass turns the object between the jaws).

The friction available is ``N * (mu - tan(theta))``: ``mu`` the documented friction coefficient,
``theta`` the worse contact normal's angle from the closing axis when the grasp engaged (a tilted
normal spends ``tan(theta)`` of every newton of squeeze pushing the object sideways, so a grasp
near the edge of the cone has little left). The grasp slips when the load exceeds it, when the
moment exceeds it times ``PATCH_RADIUS`` (torsional friction over a contact patch), or when no
jaw touches the object any more. The weld then releases and the object falls or springs back,
recorded as a ``release`` event with the reason "grasp slipped" and the figures. Nothing random is
involved: the same seed and commands give the same slip at the same step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sufia.sim.grasp_rule import FRICTION_COEFFICIENT, GraspAssessment

PATCH_RADIUS = 0.001  # m: radius of the jaw-object contact patch that resists turning about the closing axis (jaws 3.2 mm wide)


@dataclass(frozen=True)
class GraspFrame:
    """Where the grasp is, fixed at engagement: the grasp point on the object, the closing axis on the tool."""

    grasp_point_local: np.ndarray  # object body frame
    closing_axis_local: np.ndarray  # tool body frame
    lever: float  # m, from the jaws' hinge to the grasp along the jaws
    friction: float  # mu - tan(theta) at engagement: friction left per newton of grip


def grasp_frame(assessment: GraspAssessment, object_rotation, object_position, tool_rotation) -> GraspFrame:
    if assessment.worst_angle is None:
        raise ValueError("a grasp frame needs an assessment with contacts on both jaws")
    return GraspFrame(
        grasp_point_local=object_rotation.T @ (assessment.grasp_point - object_position),
        closing_axis_local=tool_rotation.T @ assessment.closing_axis,
        lever=max(1e-3, float(np.mean([c.depth for c in assessment.contacts]))),
        friction=max(0.0, FRICTION_COEFFICIENT - math.tan(assessment.worst_angle)),
    )


@dataclass(frozen=True)
class GraspLoad:
    grip: float  # N, summed jaw contact normal forces
    force: float  # N, the grasp's force on the object off the closing axis
    moment: float  # N m, weight about the closing axis
    friction: float  # friction left per newton of grip

    def slip_reason(self) -> str | None:
        if self.grip <= 0.0:
            return "the jaws no longer touch the object"
        capacity = self.friction * self.grip
        if self.force > capacity:
            return f"load {self.force:.3f} N exceeds the grip's friction {capacity:.3f} N"
        torsion = capacity * PATCH_RADIUS
        if self.moment > torsion:
            return f"moment {self.moment * 1e3:.3f} N mm about the jaws exceeds the grip's {torsion * 1e3:.3f} N mm"
        return None

    def as_detail(self) -> dict:
        return {"grip_n": round(self.grip, 5), "load_n": round(self.force, 5), "moment_nm": round(self.moment, 8),
                "friction_per_newton": round(self.friction, 4), "friction_coefficient": FRICTION_COEFFICIENT}


# As a plain int: numpy compares an array with the mujoco enum object element by element in Python (~0.4 ms).
_EQUALITY_ROW = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)


def weld_force(data, eq_id: int) -> np.ndarray:
    """The weld's translational constraint force (world frame) from the last constraint solve."""
    rows = np.flatnonzero((data.efc_type == _EQUALITY_ROW) & (data.efc_id == eq_id))
    if rows.size < 3:
        return np.zeros(3)
    return np.array(data.efc_force[rows[:3]])


def jaw_forces(model, data, contact_indices, geom_in_object: list[bool]) -> np.ndarray:
    """The jaw contacts' summed force on the object (world); ``geom_in_object[g]``: geom g is the object's."""
    wrench = np.zeros(6)
    on_object = np.zeros(3)
    contact = data.contact  # its field arrays, indexed by contact: data.contact[i] builds a struct view per call
    frames, geom1 = contact.frame, contact.geom[:, 0]
    for i in contact_indices:
        mujoco.mj_contactForce(model, data, i, wrench)
        world = frames[i].reshape(3, 3).T @ wrench[:3]  # the force geom1 exerts on geom2
        on_object += -world if geom_in_object[geom1[i]] else world
    return on_object


def static_squeeze(model, data, actuator: int) -> float:
    """The jaw servo's position term (N m): what a jaw at rest on the object presses with.

    The servo's damping term is left out. Soft contacts let a closing jaw run on into the object for a
    few milliseconds after the grasp engages, and while it decelerates the damping term cancels most of
    the servo's force (even reverses it), although a rigid jaw would be at rest and pressing fully.
    Reading the whole actuator force then made every grasp look gripless for those milliseconds."""
    return float(data.actuator_force[actuator]) - float(model.actuator_biasprm[actuator, 2]) * float(data.actuator_velocity[actuator])


def load(model, data, eq_id: int, frame: GraspFrame, object_body: int, tool_body: int, contact_indices, jaw_actuators,
         geom_in_object: list[bool]) -> GraspLoad:
    axis = data.xmat[tool_body].reshape(3, 3) @ frame.closing_axis_local
    from_jaws = jaw_forces(model, data, contact_indices, geom_in_object)
    squeeze = sum(abs(static_squeeze(model, data, a)) for a in jaw_actuators) / frame.lever
    grip = squeeze if contact_indices else 0.0
    force = weld_force(data, eq_id) + from_jaws
    tangential = force - (force @ axis) * axis
    point = data.xpos[object_body] + data.xmat[object_body].reshape(3, 3) @ frame.grasp_point_local
    # Weight of the whole subtree at its centre of mass, about the closing axis (a gravity-
    # compensated body, like the vessel's staves, carries none).
    mass = float(model.body_subtreemass[object_body]) * (1.0 - float(model.body_gravcomp[object_body]))
    weight = mass * np.asarray(model.opt.gravity)
    # Weight's moment about the closing axis: axis . (r x w).
    moment = float(np.linalg.det(np.array([axis, data.subtree_com[object_body] - point, weight])))
    return GraspLoad(grip, float(np.linalg.norm(tangential)), abs(moment), frame.friction)



def _weld_force_floats(data, eq_id: int) -> tuple[float, float, float] | None:
    """weld_force's values as floats, or None where the constraint rows are not laid out as MuJoCo
    lays them out now: the equality rows first (``data.ne`` of them), so only those are searched
    (the same rows, in the same order)."""
    ne, nefc = data.ne, data.nefc
    types = data.efc_type[: ne + 1].tolist()
    if any(kind != _EQUALITY_ROW for kind in types[:ne]) or (nefc > ne and types[ne] == _EQUALITY_ROW):
        return None
    ids = data.efc_id[:ne].tolist()
    rows = [row for row, owner in enumerate(ids) if owner == eq_id][:3]
    if len(rows) < 3:
        return 0.0, 0.0, 0.0
    force = data.efc_force
    return float(force[rows[0]]), float(force[rows[1]]), float(force[rows[2]])


# clearly_holds' margin: its floats differ from load()'s (numpy's matrix products and LAPACK's det
# round differently) by a few ulps of the terms' magnitudes; a billion ulps is far beyond that.
_MARGIN = 1e-9


def clearly_holds(model, data, eq_id: int, frame: GraspFrame, object_body: int, tool_body: int, contact_indices,
                  jaw_actuators, geom_in_object: list[bool]) -> bool:
    """True only where ``load(...)`` would give no slip_reason: the same quantities in plain floats (a
    slip check is a few dozen 3-vector operations, which cost less as floats than as numpy calls),
    compared with the grip's friction with a margin far beyond their rounding. False where the load
    is within that margin of the limit or a figure is not finite: the caller then computes ``load``
    itself, which decides (and gives the release its figures), so decisions are load()'s bit for bit."""
    if not contact_indices:
        return False
    grip = sum(abs(static_squeeze(model, data, a)) for a in jaw_actuators) / frame.lever
    capacity = frame.friction * grip
    if not grip > 0.0:
        return False
    t = data.xmat[tool_body].tolist()
    c0, c1, c2 = frame.closing_axis_local.tolist()
    ax, ay, az = t[0] * c0 + t[1] * c1 + t[2] * c2, t[3] * c0 + t[4] * c1 + t[5] * c2, t[6] * c0 + t[7] * c1 + t[8] * c2
    weld = _weld_force_floats(data, eq_id)
    if weld is None:
        return False
    fx, fy, fz = weld
    scale = abs(fx) + abs(fy) + abs(fz)
    contact, ncon = data.contact, data.ncon
    frames, geoms1 = contact.frame[:ncon].tolist(), contact.geom[:ncon, 0].tolist()  # slices: cheaper than picking rows
    wrench = np.zeros(6)
    normal_and_tangents = wrench[:3]
    for i in contact_indices:
        mujoco.mj_contactForce(model, data, i, wrench)
        n, s1, s2 = normal_and_tangents.tolist()
        f, geom1 = frames[i], geoms1[i]
        # f's rows: the contact normal and its two tangents (world); the force geom1 exerts on geom2
        wx, wy, wz = f[0] * n + f[3] * s1 + f[6] * s2, f[1] * n + f[4] * s1 + f[7] * s2, f[2] * n + f[5] * s1 + f[8] * s2
        if geom_in_object[geom1]:
            fx, fy, fz = fx - wx, fy - wy, fz - wz
        else:
            fx, fy, fz = fx + wx, fy + wy, fz + wz
        scale += abs(wx) + abs(wy) + abs(wz)
    along = fx * ax + fy * ay + fz * az
    tx, ty, tz = fx - along * ax, fy - along * ay, fz - along * az
    force = math.sqrt(tx * tx + ty * ty + tz * tz)
    if not force + _MARGIN * (scale + 1e-3) < capacity:
        return False
    r = data.xmat[object_body].tolist()
    g0, g1, g2 = frame.grasp_point_local.tolist()
    ox, oy, oz = data.xpos[object_body].tolist()
    cx, cy, cz = data.subtree_com[object_body].tolist()
    px = ox + (r[0] * g0 + r[1] * g1 + r[2] * g2)
    py = oy + (r[3] * g0 + r[4] * g1 + r[5] * g2)
    pz = oz + (r[6] * g0 + r[7] * g1 + r[8] * g2)
    rx, ry, rz = cx - px, cy - py, cz - pz
    mass = float(model.body_subtreemass[object_body]) * (1.0 - float(model.body_gravcomp[object_body]))
    gx, gy, gz = model.opt.gravity.tolist()
    wx, wy, wz = mass * gx, mass * gy, mass * gz
    # axis . (r x w), the determinant load() takes
    moment = abs(ax * (ry * wz - rz * wy) + ay * (rz * wx - rx * wz) + az * (rx * wy - ry * wx))
    lengths = (abs(rx) + abs(ry) + abs(rz) + abs(cx) + abs(cy) + abs(cz) + abs(ox) + abs(oy) + abs(oz)
               + abs(g0) + abs(g1) + abs(g2))
    bound = _MARGIN * (abs(ax) + abs(ay) + abs(az)) * (abs(wx) + abs(wy) + abs(wz)) * lengths
    return moment + bound + 1e-15 < capacity * PATCH_RADIUS
