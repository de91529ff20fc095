"""Grasping, in one of two modes (``GRASP_MODES``), chosen per trial by ``Scenario.grasp``.

``weld`` (the default): an activated weld constraint, in the style of SurRoL, that engages only
when the grasp is earned. While a close command is pending, every step the antipodal rule
(:mod:`sufia.sim.grasp_rule`) is applied to each graspable object both jaws touch: inner faces on
the object, contact normals inside the friction cone of the closing axis, a cross-section that
fits the jaws. A needle pinched along its wire, a shunt pressed end to end or a rim touched by
the jaw tips is not grasped: the jaws keep colliding with it and push it. The squeeze may turn an
object into the jaws, as friction does (see ALIGNED_ANGLE): jaws closing obliquely on a free wire
slide along it and turn it square, however far off they met it, as the stiff-contact friction grasp
does; the rule judges the contacts once the turning stops. Once a jaw tip has pressed on the
object, that close grasps nothing (the jaws ride on it instead of closing around it). Once engaged, the weld holds the object at the relative pose it had at that
moment, until the jaw is commanded open, a ``grasp_slip`` perturbation fires, or the grasp slips
under its load by the deterministic rule of :mod:`sufia.sim.grasp_slip` (a marginal grasp: near
the cone's edge, or far from the centre of mass).

``friction``: no weld; the jaws hold by friction with stiff contacts
(:mod:`sufia.sim.grasp_friction`). Slower; the physics the weld rule is calibrated against.

Why a weld by default: a friction grasp of a sub-millimetre wire needs contacts so stiff that
the simulation runs several times slower; the paper's simulator and SurRoL both attach the
object once it is properly grasped. ``GRASP_RULE`` names the rule and its version; trial headers
record it (``versions["grasp_rule"]``), so a replay under another rule says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from sufia.errors import UsageError
from sufia.sim import grasp_friction, grasp_rule, grasp_slip
from sufia.sim.psm import jaw_bodies, jaw_joint_names, tool_body
from sufia.sim.scene import Scene, weld_name

GRASP_MODES = ("weld", "friction")
GRASP_RULE = {"weld": f"{grasp_rule.RULE_NAME}-weld/{grasp_rule.RULE_VERSION}", "friction": "stiff-friction/1"}
# A grasp whose contact normals are this close to the closing axis engages at once. A worse one
# (still inside the cone) engages once the squeeze stops turning the object towards the closing
# axis (the angle improves by less than ANGLE_PROGRESS in a step) or the jaws stop closing: until
# then the jaws keep aligning the object, as they do with friction alone.
ALIGNED_ANGLE = grasp_rule.CONE_HALF_ANGLE / 2
ANGLE_PROGRESS = 1e-3  # rad per step
JAW_SETTLED_SPEED = 0.05  # rad/s: the jaws have stopped closing
SLIP_CHECK_STEPS = 5  # the slip rule reads the load every 5 steps (5 ms): deterministic, and cheap
# What trial files recorded before the rule was versioned used: a weld on any two-jaw contact.
LEGACY_GRASP_RULE = "two-jaw-contact-weld/0"
_ENGAGE_REASON = "both jaws closed on the object"  # the grasp event's reason, unchanged since 0.1.0
_NO_WORK_AHEAD = 1 << 30  # idle_updates(): no update() call has work until a command changes a grip


def grasp_rule_name(mode: str) -> str:
    """The versioned name of the grasp rule of ``mode`` (recorded in trial headers)."""
    if mode not in GRASP_RULE:
        raise UsageError(f"unknown grasp mode {mode!r}; valid: {', '.join(GRASP_MODES)}")
    return GRASP_RULE[mode]


@dataclass
class ArmGrip:
    """Grasp state of one arm."""

    armed: bool = False  # a close command is pending (weld: the next antipodal contact engages)
    held: str | None = None
    engaged_at: float = 0.0
    frame: grasp_slip.GraspFrame | None = None
    last_assessment: grasp_rule.GraspAssessment | None = None  # the rule's latest verdict while armed
    aligning_angle: float | None = None  # weld: the last step's contact angle while the squeeze aligns the object
    pushed: str | None = None  # weld: why this close pushes the object instead of grasping it (a jaw tip pressed on it)
    touch_steps: int = 0  # friction mode: consecutive steps with both jaws on the candidate object
    gone_steps: int = 0  # friction mode: consecutive steps without
    candidate: str | None = None


@dataclass(frozen=True)
class GraspChange:
    arm: str
    obj: str
    engaged: bool  # True: grasp; False: release
    reason: str
    detail: dict = field(default_factory=dict)


class GraspManager:
    def __init__(self, model: mujoco.MjModel, scene: Scene, mode: str = "weld"):
        grasp_rule_name(mode)
        self.mode = mode
        self.model = model
        self.arms = scene.arms
        graspable = [o for o in scene.objects if o.graspable]
        self.grips = {arm: ArmGrip() for arm in self.arms}
        self._steps = 0
        self._objects = [o.name for o in graspable]
        self._object_body = {o.name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, o.body) for o in graspable}
        # per object, geom id -> whether it is in the object's subtree (also the slip check's, per contact and step)
        self._geom_in_object = {
            obj.name: [_in_subtree(model, int(model.geom_bodyid[gid]), self._object_body[obj.name]) for gid in range(model.ngeom)]
            for obj in graspable
        }
        # geom id -> graspable object index (or -1; a later object's wins); geom id -> 2 * arm index + jaw (or -1).
        self._geom_object = np.full(max(model.ngeom, 1), -1, dtype=np.int64)
        for index, obj in enumerate(graspable):
            self._geom_object[np.flatnonzero(self._geom_in_object[obj.name])] = index
        self._geom_jaw = np.full(max(model.ngeom, 1), -1, dtype=np.int64)
        self._jaw_geoms: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for a, arm in enumerate(self.arms):
            ids = []
            for k, body in enumerate(jaw_bodies(arm)):
                bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
                ids.append(np.flatnonzero(model.geom_bodyid == bid))
                self._geom_jaw[ids[-1]] = 2 * a + k
            self._jaw_geoms[arm] = (ids[0], ids[1])
        self._geom_object_list: list[int] = self._geom_object.tolist()  # for the per-contact loops
        self._geom_jaw_list: list[int] = self._geom_jaw.tolist()
        self._jaw_dofs = {
            arm: [int(model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in jaw_joint_names(arm)]
            for arm in self.arms
        }
        self._jaw_actuators = {
            arm: [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{j}_act") for j in jaw_joint_names(arm)] for arm in self.arms
        }
        self._tool_body = {arm: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, tool_body(arm)) for arm in self.arms}
        self._weld = {
            (arm, obj): mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, weld_name(arm, obj))
            for arm in self.arms
            for obj in self._objects
        }
        if mode == "friction":
            geoms = np.flatnonzero((self._geom_object >= 0) | (self._geom_jaw >= 0))
            grasp_friction.stiffen_contacts(model, geoms)
            self._debounce = max(1, round(grasp_friction.HOLD_DEBOUNCE_S / model.opt.timestep))

    @property
    def object_names(self) -> list[str]:
        return list(self._objects)

    def reset(self) -> None:
        """Forget every grip (for a workspace whose state is restored to one without a grasp)."""
        self.grips = {arm: ArmGrip() for arm in self.arms}
        self._steps = 0

    def jaw_object_contacts(self, data: mujoco.MjData, arm: str, index: int) -> list[list[tuple[int, int]]]:
        """For each of ``arm``'s jaws, its contacts (contact index, jaw geom id) with graspable object ``index``."""
        touching = self._jaw_contacts(data) if data.ncon else {}
        a = self.arms.index(arm)
        return [touching.get((2 * a + k, index), []) for k in (0, 1)]

    def arm_close(self, arm: str) -> None:
        self.grips[arm].armed = True

    def holders(self, obj: str) -> list[str]:
        return [arm for arm, grip in self.grips.items() if grip.held == obj]

    def update(self, data: mujoco.MjData, sim_time: float) -> list[GraspChange]:
        """Engage, slip or (friction mode) track holding, from the current contacts."""
        if not self._objects:
            return []
        if self.mode == "friction":
            return self._track_friction(data, sim_time)
        self._steps += 1
        changes = self._slips(data, sim_time) if self._steps % SLIP_CHECK_STEPS == 0 else []
        pending = [arm for arm, grip in self.grips.items() if grip.armed and grip.held is None]
        if not pending or data.ncon == 0:
            return changes
        touching = self._jaw_contacts(data)
        for arm in pending:
            a = self.arms.index(arm)
            for index, obj in enumerate(self._objects):
                by_jaw = [touching.get((2 * a + k, index), []) for k in (0, 1)]
                if not by_jaw[0] or not by_jaw[1]:
                    continue
                grip = self.grips[arm]
                verdict = grasp_rule.assess(self.model, data, self._jaw_geoms[arm], by_jaw)
                self._note_push(grip, verdict)
                if (grip.pushed is None and verdict.engages and verdict.worst_angle is not None
                        and self._done_aligning(data, arm, verdict.worst_angle)):
                    self._engage(data, arm, obj, sim_time, verdict)
                    changes.append(GraspChange(arm, obj, True, _ENGAGE_REASON))
                    break
        return changes

    def idle_updates(self) -> int:
        """How many of the next update() calls would do nothing but count the step, so the workspace
        may take those steps in one mj_step call (0: the next call has work). Mirrors update()."""
        grips = self.grips.values()
        if not self._objects:
            return _NO_WORK_AHEAD
        if self.mode == "friction":
            return 0 if any(grip.armed or grip.held is not None for grip in grips) else _NO_WORK_AHEAD
        if any(grip.armed and grip.held is None for grip in grips):
            return 0  # a pending close reads the contacts every step
        if any(grip.held is not None and grip.frame is not None for grip in grips):
            return -(self._steps + 1) % SLIP_CHECK_STEPS  # the calls before the next slip check
        return _NO_WORK_AHEAD

    def skip_idle(self, steps: int) -> None:
        """Count ``steps`` update() calls that idle_updates() said would do nothing else."""
        if self._objects and self.mode != "friction":
            self._steps += steps

    def release(self, data: mujoco.MjData, arm: str, reason: str, detail: dict | None = None) -> GraspChange | None:
        grip = self.grips[arm]
        grip.armed = False
        grip.aligning_angle = grip.pushed = None
        grip.touch_steps = grip.gone_steps = 0
        grip.candidate = None
        if grip.held is None:
            return None
        obj = grip.held
        if self.mode == "weld":
            data.eq_active[self._weld[(arm, obj)]] = 0
        grip.held, grip.frame = None, None
        return GraspChange(arm, obj, False, reason, dict(detail or {}))

    # --- internals ----------------------------------------------------------------------------
    def _jaw_contacts(self, data: mujoco.MjData) -> dict[tuple[int, int], list[tuple[int, int]]]:
        """(jaw slot, object index) -> [(contact index, jaw geom id)] for jaw-object contacts."""
        return self._contacts_by_jaw(data.contact.geom[: data.ncon].tolist())

    def _contacts_by_jaw(self, pairs: list[list[int]]) -> dict[tuple[int, int], list[tuple[int, int]]]:
        # Plain Python over a few dozen contacts: a dozen small numpy operations cost more (~0.1 ms a call).
        jaw_of, object_of = self._geom_jaw_list, self._geom_object_list
        # (slot, object, contact, jaw geom), the jaw as geom 1 first, then as geom 2, each in contact order
        first: list[tuple[int, int, int, int]] = []
        second: list[tuple[int, int, int, int]] = []
        for i, (geom1, geom2) in enumerate(pairs):
            if geom1 < 0 or geom2 < 0:
                continue
            if jaw_of[geom1] >= 0 and object_of[geom2] >= 0:
                first.append((jaw_of[geom1], object_of[geom2], i, geom1))
            if jaw_of[geom2] >= 0 and object_of[geom1] >= 0:
                second.append((jaw_of[geom2], object_of[geom1], i, geom2))
        found: dict[tuple[int, int], list[tuple[int, int]]] = {}
        for slot, index, i, jaw_geom in first + second:
            found.setdefault((slot, index), []).append((i, jaw_geom))
        return found

    @staticmethod
    def _note_push(grip: ArmGrip, verdict: grasp_rule.GraspAssessment) -> None:
        """Whether this close only pushes the object: a jaw tip pressed on it."""
        grip.last_assessment = verdict
        first_touch = grip.aligning_angle is None
        if verdict.worst_angle is not None and first_touch:
            grip.aligning_angle = verdict.worst_angle
        if grip.pushed is not None:
            return
        if any(c.where == "tip" for c in verdict.contacts):
            grip.pushed = verdict.reason

    def _done_aligning(self, data: mujoco.MjData, arm: str, angle: float) -> bool:
        grip = self.grips[arm]
        previous, grip.aligning_angle = grip.aligning_angle, angle  # the first touch set it
        if angle <= ALIGNED_ANGLE or abs(float(data.qvel[self._jaw_dofs[arm]].sum())) < JAW_SETTLED_SPEED:
            return True
        return previous is not None and angle > previous - ANGLE_PROGRESS

    def _engage(self, data: mujoco.MjData, arm: str, obj: str, sim_time: float, verdict: grasp_rule.GraspAssessment) -> None:
        # xpos/xquat lag qpos by one step after mj_step; refresh them so the weld locks the
        # object exactly where it is now.
        mujoco.mj_kinematics(self.model, data)
        body1, body2 = self._object_body[obj], self._tool_body[arm]
        p1, q1 = data.xpos[body1], data.xquat[body1]
        p2, q2 = data.xpos[body2], data.xquat[body2]
        r1 = data.xmat[body1].reshape(3, 3)
        eq = self._weld[(arm, obj)]
        # relpose = pose of body2 in the frame of body1; anchor at body2's origin.
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = r1.T @ (p2 - p1)
        q1_inv = np.zeros(4)
        mujoco.mju_negQuat(q1_inv, q1)
        rel = np.zeros(4)
        mujoco.mju_mulQuat(rel, q1_inv, q2)
        self.model.eq_data[eq, 6:10] = rel
        data.eq_active[eq] = 1
        grip = self.grips[arm]
        grip.held, grip.armed, grip.engaged_at = obj, False, sim_time
        grip.frame = grasp_slip.grasp_frame(verdict, r1.copy(), p1.copy(), data.xmat[body2].reshape(3, 3).copy())

    def _slips(self, data: mujoco.MjData, sim_time: float) -> list[GraspChange]:
        changes: list[GraspChange] = []
        held = [(arm, grip.held, grip.frame) for arm, grip in self.grips.items()
                if grip.held is not None and grip.frame is not None]
        if not held:
            return changes
        pairs = data.contact.geom[: data.ncon].tolist()
        touching = self._contacts_by_jaw(pairs) if pairs else {}
        for arm, obj, frame in held:
            a = self.arms.index(arm)
            index = self._objects.index(obj)
            contacts = [i for k in (0, 1) for i, _ in touching.get((2 * a + k, index), [])]
            if self._supported(pairs, index, set(contacts)):
                continue  # resting on something else: the grasp carries no load
            where = (self.model, data, self._weld[(arm, obj)], frame, self._object_body[obj], self._tool_body[arm],
                     contacts, self._jaw_actuators[arm], self._geom_in_object[obj])
            if grasp_slip.clearly_holds(*where):
                continue  # load() would find no slip (the common case, at a third of its cost)
            load = grasp_slip.load(*where)
            why = load.slip_reason()
            if why is not None:
                change = self.release(data, arm, f"grasp slipped: {why}", {"kind": "slip", **load.as_detail()})
                if change is not None:  # it was held
                    changes.append(change)
        return changes

    def _supported(self, pairs: list[list[int]], index: int, jaw_contacts: set[int]) -> bool:
        """Whether object ``index`` touches anything but the given jaw contacts (``pairs``: the contacts' geoms)."""
        object_of = self._geom_object_list
        for i, (geom1, geom2) in enumerate(pairs):
            # a geom id of -1 (a flex contact) reads geom 0's object, as np.maximum(id, 0) did
            if (object_of[max(geom1, 0)] == index or object_of[max(geom2, 0)] == index) and i not in jaw_contacts:
                return True
        return False

    def _track_friction(self, data: mujoco.MjData, sim_time: float) -> list[GraspChange]:
        changes = []
        touching = self._jaw_contacts(data) if data.ncon else {}
        for a, (arm, grip) in enumerate(self.grips.items()):
            if not grip.armed and grip.held is None:
                continue
            both = [obj for index, obj in enumerate(self._objects) if (2 * a, index) in touching and (2 * a + 1, index) in touching]
            if grip.held is None:
                obj = both[0] if both else None
                grip.touch_steps = grip.touch_steps + 1 if obj is not None and obj == grip.candidate else int(obj is not None)
                grip.candidate = obj
                if obj is not None and grip.touch_steps >= self._debounce:
                    grip.held, grip.engaged_at, grip.gone_steps = obj, sim_time, 0
                    changes.append(GraspChange(arm, obj, True, "both jaws hold the object by friction"))
            else:
                grip.gone_steps = 0 if grip.held in both else grip.gone_steps + 1
                if grip.gone_steps >= self._debounce:
                    obj = grip.held
                    grip.held, grip.touch_steps, grip.candidate = None, 0, None
                    changes.append(GraspChange(arm, obj, False, "grasp slipped: the jaws lost contact with the object", {"kind": "slip"}))
        return changes


def _in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body != 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0
