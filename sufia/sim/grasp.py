"""Grasping by an activated weld constraint, in the style of SurRoL.

Why a weld rather than friction: a friction grasp of a sub-millimetre needle wire only holds with
very stiff contacts (solimp 0.999, solref 0.002, elliptic cones, impratio >= 10, see DESIGN.md),
which cost several times the simulation speed and are sensitive to the exact jaw angle; the
paper's simulator (ORBIT-Surgical) and SurRoL both attach the object once it is properly
grasped. The weld keeps the physics honest where it matters for the tasks: it engages only when

  1. the jaw of that arm is closing (a close command was given and not yet satisfied), and
  2. both jaws are in contact with the same graspable object,

so a gripper that closes beside the needle, above it, or with only one jaw on it grasps nothing.
The weld holds the object at the relative pose it had at the moment of engagement; it is
released as soon as the jaw is commanded open (or by a ``grasp_slip`` perturbation). The jaws
keep colliding with the object throughout, so the object still pushes and is pushed by them.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sufia.sim.psm import jaw_bodies, tool_body
from sufia.sim.scene import Scene, weld_name


@dataclass
class ArmGrip:
    """Grasp state of one arm."""

    armed: bool = False  # a close command is pending: the next two-jaw contact engages the weld
    held: str | None = None
    engaged_at: float = 0.0


@dataclass(frozen=True)
class GraspChange:
    arm: str
    obj: str
    engaged: bool  # True: grasp; False: release
    reason: str


class GraspManager:
    def __init__(self, model: mujoco.MjModel, scene: Scene):
        self.model = model
        self.arms = scene.arms
        graspable = [o for o in scene.objects if o.graspable]
        self.grips = {arm: ArmGrip() for arm in self.arms}
        # geom id -> object index (or -1) for graspable objects; geom id -> (arm, jaw) for jaws.
        self._geom_object = np.full(max(model.ngeom, 1), -1, dtype=np.int64)
        self._objects = [o.name for o in graspable]
        self._object_body = {o.name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, o.body) for o in graspable}
        # Flex (deformable) parts of a graspable object count as the object too.
        self._flex_object = np.full(max(model.nflex, 1), -1, dtype=np.int64)
        for index, obj in enumerate(graspable):
            root = self._object_body[obj.name]
            for gid in range(model.ngeom):
                if _in_subtree(model, int(model.geom_bodyid[gid]), root):
                    self._geom_object[gid] = index
            for flex in obj.flexes:
                self._flex_object[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, flex)] = index
        self._jaw_geoms: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for arm in self.arms:
            ids = []
            for body in jaw_bodies(arm):
                bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
                ids.append(np.flatnonzero(model.geom_bodyid == bid))
            self._jaw_geoms[arm] = (ids[0], ids[1])
        self._tool_body = {arm: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, tool_body(arm)) for arm in self.arms}
        self._weld = {
            (arm, obj): mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, weld_name(arm, obj))
            for arm in self.arms
            for obj in self._objects
        }

    @property
    def object_names(self) -> list[str]:
        return list(self._objects)

    def arm_close(self, arm: str) -> None:
        self.grips[arm].armed = True

    def holders(self, obj: str) -> list[str]:
        return [arm for arm, grip in self.grips.items() if grip.held == obj]

    def engage_ready(self, data: mujoco.MjData, sim_time: float) -> list[GraspChange]:
        """Engage the weld for every armed arm whose two jaws touch the same object."""
        changes = []
        pending = [arm for arm, grip in self.grips.items() if grip.armed and grip.held is None]
        if not pending or data.ncon == 0 or not self._objects:
            return changes
        contacts = data.contact
        geoms, flexes = contacts.geom[: data.ncon], contacts.flex[: data.ncon]
        for arm in pending:
            obj = self._two_jaw_object(arm, geoms, flexes)
            if obj is None:
                continue
            self._engage(data, arm, obj, sim_time)
            changes.append(GraspChange(arm, obj, True, "both jaws closed on the object"))
        return changes

    def release(self, data: mujoco.MjData, arm: str, reason: str) -> GraspChange | None:
        grip = self.grips[arm]
        grip.armed = False
        if grip.held is None:
            return None
        obj = grip.held
        data.eq_active[self._weld[(arm, obj)]] = 0
        grip.held = None
        return GraspChange(arm, obj, False, reason)

    def _two_jaw_object(self, arm: str, geoms: np.ndarray, flexes: np.ndarray) -> str | None:
        """The graspable object both jaws of ``arm`` touch, if any."""
        touched = []
        for jaw in self._jaw_geoms[arm]:
            objects = []
            for side, other in ((0, 1), (1, 0)):
                rows = np.isin(geoms[:, side], jaw)
                other_geoms, other_flexes = geoms[rows, other], flexes[rows, other]
                objects.append(self._geom_object[other_geoms[other_geoms >= 0]])
                objects.append(self._flex_object[other_flexes[other_flexes >= 0]])
            found = np.concatenate(objects)
            touched.append(set(int(i) for i in found[found >= 0]))
        common = sorted(touched[0] & touched[1])
        return self._objects[common[0]] if common else None

    def _engage(self, data: mujoco.MjData, arm: str, obj: str, sim_time: float) -> None:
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


def _in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body != 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0
