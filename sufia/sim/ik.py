"""Inverse kinematics of one PSM for a tool-tip position and gripper orientation.

The solution is analytic (the RCM makes the shaft direction a function of the wrist position; the
wrist offsets are resolved by a short fixed-point iteration), then checked against MuJoCo's own
forward kinematics on a scratch MjData and polished by damped Newton steps if needed, so what the
solver returns is exactly what the simulated arm reaches. A target outside the workspace or past a
joint limit raises ReachError naming the arm and the target; nothing is ever clamped silently.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from sufia.errors import ReachError
from sufia.sim.psm import (
    ARM_LIMITS,
    WRIST_PITCH_FROM_RCM,
    WRIST_PITCH_TO_YAW,
    WRIST_YAW_TO_TIP,
    joint_names,
    tip_site,
)

TABLE_SURFACE = 0.0  # targets below it are inside the table
POSITION_TOLERANCE = 1e-6  # metres: what a returned solution reaches in MuJoCo's kinematics
ORIENTATION_TOLERANCE = 1e-5  # radians
_SITE_FROM_TOOL = np.diag([1.0, -1.0, -1.0])  # the tip site is the tool body turned by pi about x
_TWO_PI = 2 * math.pi


def down_rotation(yaw: float) -> np.ndarray:
    """Tip-site rotation for the gripper pointing straight down, jaws closing along
    (cos yaw, sin yaw, 0) (sufia's grasp-yaw convention)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_x_many(angles: list[float]) -> np.ndarray:
    out = np.zeros((len(angles), 3, 3))
    out[:, 0, 0] = 1.0
    c, s = list(map(math.cos, angles)), list(map(math.sin, angles))
    out[:, 1, 1], out[:, 1, 2], out[:, 2, 1], out[:, 2, 2] = c, np.negative(s), s, c
    return out


def _rot_y_many(angles: list[float]) -> np.ndarray:
    out = np.zeros((len(angles), 3, 3))
    out[:, 1, 1] = 1.0
    c, s = list(map(math.cos, angles)), list(map(math.sin, angles))
    out[:, 0, 0], out[:, 0, 2], out[:, 2, 0], out[:, 2, 2] = c, s, np.negative(s), c
    return out


def _rot_z_many(angles: list[float]) -> np.ndarray:
    out = np.zeros((len(angles), 3, 3))
    out[:, 2, 2] = 1.0
    c, s = list(map(math.cos, angles)), list(map(math.sin, angles))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, np.negative(s), s, c
    return out


def _down_rotations(yaws: np.ndarray) -> np.ndarray:
    out = np.zeros((len(yaws), 3, 3))
    c, s = [math.cos(float(y)) for y in yaws], [math.sin(float(y)) for y in yaws]
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, s, s, np.negative(c), -1.0
    return out


def format_target(position, yaw: float | None = None) -> str:
    x, y, z = (float(v) for v in position)
    text = f"({x:.4f}, {y:.4f}, {z:.4f}) m"
    return text if yaw is None else f"{text} yaw {yaw:.3f} rad"


class _TargetLabel:
    """format_target(position, yaw), formatted only if an error message uses it (a planned path
    labels every sample, and almost none of them fails)."""

    __slots__ = ("position", "yaw")

    def __init__(self, position, yaw: float | None) -> None:
        self.position, self.yaw = position, yaw

    def __str__(self) -> str:
        return format_target(self.position, self.yaw)

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)


class ArmIK:
    """IK for one arm of a compiled scene."""

    def __init__(self, model: mujoco.MjModel, arm: str):
        self.model, self.arm = model, arm
        self.scratch = mujoco.MjData(model)
        names = joint_names(arm)
        jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        if min(jids) < 0:
            raise ValueError(f"scene has no arm {arm!r}")
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in jids])
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in jids])
        first = int(self.qpos_adr[0])  # the arm's joints are consecutive in qpos: written through a slice
        self._qpos = slice(first, first + 6) if self.qpos_adr.tolist() == list(range(first, first + 6)) else self.qpos_adr
        self.site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, tip_site(arm))
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{arm}_base")
        mujoco.mj_kinematics(model, self.scratch)
        self.rcm = self.scratch.xpos[base].copy()
        self.base_rotation = self.scratch.xmat[base].reshape(3, 3).copy()
        self.limits = ARM_LIMITS.copy()

    # --- forward kinematics through MuJoCo -------------------------------------------------
    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tip position and site rotation for arm joints ``q`` (other joints at qpos0)."""
        d = self.scratch
        d.qpos[self._qpos] = q
        mujoco.mj_kinematics(self.model, d)
        return d.site_xpos[self.site_id].copy(), d.site_xmat[self.site_id].reshape(3, 3).copy()

    # --- inverse kinematics -----------------------------------------------------------------
    def solve(self, position, rotation: np.ndarray, seed: np.ndarray | None = None, yaw: float | None = None) -> np.ndarray:
        """Joint vector reaching tip ``position`` with site ``rotation``; ReachError if none.
        ``yaw`` only labels the target in error messages."""
        target = np.asarray(position, dtype=float)
        label = _TargetLabel(target, yaw)
        if target[2] < TABLE_SURFACE:
            raise ReachError(f"{self.arm} cannot reach target {label}: it is inside the table (z < {TABLE_SURFACE:g} m)")
        q = self._analytic(target, rotation, seed, label)
        q = self._polish(q, target, rotation, label)
        self._check_limits(q, label)
        return q

    def solve_down(self, position, yaw: float, seed: np.ndarray | None = None) -> np.ndarray:
        """Gripper pointing straight down, jaws closing along (cos yaw, sin yaw, 0)."""
        return self.solve(position, down_rotation(yaw), seed, yaw)

    def plan_down(self, positions: np.ndarray, yaws: np.ndarray) -> DownPath:
        """The analytic part of ``solve_down`` for many samples at once (a straight move's path);
        ``DownPath.solve(i, seed)`` then finishes sample ``i`` exactly as ``solve_down`` would."""
        return DownPath(self, np.asarray(positions, dtype=float), np.asarray(yaws, dtype=float))

    def _analytic(self, target: np.ndarray, rotation: np.ndarray, seed: np.ndarray | None, label: str | _TargetLabel) -> np.ndarray:
        tool = rotation @ _SITE_FROM_TOOL  # rotation of the wrist-yaw body
        approach = -tool[:, 2]  # tool bodies point along local -z
        yaw_point = target - WRIST_YAW_TO_TIP * approach
        link = -approach  # from the wrist-yaw axis back to the wrist-pitch axis, first guess
        for _ in range(30):
            pitch_point = yaw_point + WRIST_PITCH_TO_YAW * link
            offset = pitch_point - self.rcm
            distance = float(np.linalg.norm(offset))
            if distance < 1e-9:
                raise ReachError(f"{self.arm} cannot reach target {label}: it puts the wrist on the remote centre of motion")
            d_base = self.base_rotation.T @ (offset / distance)
            pitch = math.asin(max(-1.0, min(1.0, -d_base[0])))
            yaw = math.atan2(d_base[1], -d_base[2])
            shaft = self.base_rotation @ _rot_x(yaw) @ _rot_y(pitch)
            m = shaft.T @ tool
            wrist_pitch = math.asin(max(-1.0, min(1.0, m[2, 1])))
            wrist_yaw = math.atan2(-m[2, 0], m[2, 2])
            roll = math.atan2(-m[0, 1], m[1, 1])
            new_link = shaft @ _rot_z(roll) @ _rot_x(wrist_pitch) @ np.array([0.0, 0.0, 1.0])
            converged = np.linalg.norm(new_link - link) < 1e-12
            link = new_link
            if converged:
                break
        insertion = distance - WRIST_PITCH_FROM_RCM
        roll = self._nearest_roll(roll, None if seed is None else float(seed[3]))
        return np.array([yaw, pitch, insertion, roll, wrist_pitch, wrist_yaw])

    def _analytic_batch(self, targets: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``_analytic`` for rows of targets and rotations, bit for bit: every array operation is the
        per-sample one applied along a leading axis (numpy's stacked matmul runs the same BLAS call
        per matrix, elementwise arithmetic is exact IEEE), the scalar trigonometry stays in ``math``,
        and each row leaves the fixed-point loop at the iteration the scalar loop would.
        Returns joints (roll not yet chosen against a seed) and a mask of rows on the RCM."""
        n = len(targets)
        tool = rotations @ _SITE_FROM_TOOL
        approach = -tool[:, :, 2]
        yaw_point = targets - WRIST_YAW_TO_TIP * approach
        link = -approach
        joints = np.empty((n, 6))
        on_rcm = np.zeros(n, dtype=bool)
        active = np.arange(n)
        base_t = self.base_rotation.T
        e3 = np.array([0.0, 0.0, 1.0])
        for _ in range(30):
            if active.size == 0:
                break
            pitch_point = yaw_point[active] + WRIST_PITCH_TO_YAW * link[active]
            offset = pitch_point - self.rcm
            distance = np.sqrt((offset[:, None, :] @ offset[:, :, None])[:, 0, 0])  # norm: the same ddot
            close = distance < 1e-9
            if close.any():
                on_rcm[active[close]] = True
                keep = ~close
                active, offset, distance = active[keep], offset[keep], distance[keep]
                if active.size == 0:
                    break
            d_base = (base_t @ (offset / distance[:, None])[:, :, None])[:, :, 0]
            # math's functions over tolist()'s floats (numpy's own may round differently); fmax/fmin clamp
            # as the scalar max(-1.0, min(1.0, v)) does, NaN included (it clamps NaN to 1.0); negation is exact.
            pitch = list(map(math.asin, np.fmax(-1.0, np.fmin(1.0, -d_base[:, 0])).tolist()))
            yaw = list(map(math.atan2, d_base[:, 1].tolist(), (-d_base[:, 2]).tolist()))
            shaft = self.base_rotation @ _rot_x_many(yaw) @ _rot_y_many(pitch)
            m = shaft.transpose(0, 2, 1) @ tool[active]
            wrist_pitch = list(map(math.asin, np.fmax(-1.0, np.fmin(1.0, m[:, 2, 1])).tolist()))
            wrist_yaw = list(map(math.atan2, (-m[:, 2, 0]).tolist(), m[:, 2, 2].tolist()))
            roll = list(map(math.atan2, (-m[:, 0, 1]).tolist(), m[:, 1, 1].tolist()))
            new_link = shaft @ _rot_z_many(roll) @ _rot_x_many(wrist_pitch) @ e3
            step = new_link - link[active]
            converged = np.sqrt((step[:, None, :] @ step[:, :, None])[:, 0, 0]) < 1e-12
            link[active] = new_link
            joints[active] = np.column_stack(
                [yaw, pitch, distance - WRIST_PITCH_FROM_RCM, roll, wrist_pitch, wrist_yaw]
            )
            active = active[~converged]
        return joints, on_rcm

    def _nearest_roll(self, roll: float, seed_roll: float | None) -> float:
        lo, hi = self.limits[3]
        options = [roll + k * _TWO_PI for k in (-1, 0, 1) if lo <= roll + k * _TWO_PI <= hi]
        if not options:
            return roll
        reference = 0.0 if seed_roll is None else seed_roll
        return min(options, key=lambda r: abs(r - reference))

    def _errors(self, q: np.ndarray, target: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        position, current = self.forward(q)
        e_pos = target - position
        # 0.5 * sum over columns of cross(current[:, i], rotation[:, i]), written out in floats with
        # np.cross's own operations in its order (a1*b2 - a2*b1, ...) and the sum's (0 + c0 + c1 + c2):
        # the same bits, without numpy's per-call overhead (this runs once per planned sample).
        a, b = current.T.tolist(), rotation.T.tolist()
        x = y = z = 0
        for (a0, a1, a2), (b0, b1, b2) in zip(a, b):
            x, y, z = x + (a1 * b2 - a2 * b1), y + (a2 * b0 - a0 * b2), z + (a0 * b1 - a1 * b0)
        e_rot = np.array([0.5 * x, 0.5 * y, 0.5 * z])
        return e_pos, e_rot

    def _polish(self, q: np.ndarray, target: np.ndarray, rotation: np.ndarray, label: str | _TargetLabel) -> np.ndarray:
        jacp, jacr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        for _ in range(20):
            e_pos, e_rot = self._errors(q, target, rotation)
            # sqrt(x.dot(x)) is what np.linalg.norm computes for a vector, without its per-call checks.
            if math.sqrt(e_pos.dot(e_pos)) < POSITION_TOLERANCE and math.sqrt(e_rot.dot(e_rot)) < ORIENTATION_TOLERANCE:
                return q
            mujoco.mj_comPos(self.model, self.scratch)
            mujoco.mj_jacSite(self.model, self.scratch, jacp, jacr, self.site_id)
            jac = np.vstack([jacp[:, self.dof_adr], jacr[:, self.dof_adr]])
            error = np.concatenate([e_pos, e_rot])
            q = q + np.linalg.solve(jac.T @ jac + 1e-10 * np.eye(6), jac.T @ error)
        e_pos, e_rot = self._errors(q, target, rotation)
        if np.linalg.norm(e_pos) > 1e-5 or np.linalg.norm(e_rot) > 1e-4:
            raise ReachError(
                f"{self.arm} cannot reach target {label}: no joint solution reaches it "
                f"(residual {np.linalg.norm(e_pos) * 1000:.3f} mm)"
            )
        return q

    def _check_limits(self, q: np.ndarray, label: str | _TargetLabel) -> None:
        values, limits = q.tolist(), self.limits.tolist()  # the same floats, compared without numpy scalars
        # Insertion first: a target too far away is "outside the workspace" whatever else it breaks.
        for index in (2, 0, 1, 3, 4, 5):
            value, (lo, hi) = values[index], limits[index]
            if not lo <= value <= hi:
                names = joint_names(self.arm)
                kind = "outside the workspace" if index == 2 else "past a joint limit"
                raise ReachError(
                    f"{self.arm} cannot reach target {label}: {kind} "
                    f"({names[index]} would be {value:.4f}, limits {lo:g} .. {hi:g})"
                )


class DownPath:
    """Samples of a gripper-down path with the analytic IK done for all of them at once; each
    sample is finished (roll against its seed, MuJoCo check and polish, limits) one at a time, in
    order, exactly as ``ArmIK.solve_down`` does it, errors included."""

    def __init__(self, ik: ArmIK, positions: np.ndarray, yaws: np.ndarray):
        self.ik, self.positions, self.yaws = ik, positions, yaws
        self.rotations = _down_rotations(yaws)
        above = positions[:, 2] >= TABLE_SURFACE
        self.joints = np.empty((len(positions), 6))
        self.on_rcm = np.zeros(len(positions), dtype=bool)
        if above.any():
            self.joints[above], self.on_rcm[above] = ik._analytic_batch(positions[above], self.rotations[above])

    def __len__(self) -> int:
        return len(self.positions)

    def solve(self, index: int, seed: np.ndarray | None) -> np.ndarray:
        ik, target, rotation = self.ik, self.positions[index], self.rotations[index]
        label = _TargetLabel(target, float(self.yaws[index]))
        if target[2] < TABLE_SURFACE:
            raise ReachError(f"{ik.arm} cannot reach target {label}: it is inside the table (z < {TABLE_SURFACE:g} m)")
        if self.on_rcm[index]:
            raise ReachError(f"{ik.arm} cannot reach target {label}: it puts the wrist on the remote centre of motion")
        q = self.joints[index].copy()
        q[3] = ik._nearest_roll(float(q[3]), None if seed is None else float(seed[3]))
        q = ik._polish(q, target, rotation, label)
        ik._check_limits(q, label)
        return q
