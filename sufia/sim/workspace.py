"""The simulated dVRK workspace: a compiled scene, its state, the grasp logic, perturbations,
the endoscope, and the records it emits.

``Workspace.step`` is the only place physics advances. Each step it applies the scenario's
perturbations (see :mod:`sufia.sim.perturbations`), engages or releases grasps
(:mod:`sufia.sim.grasp`), calls ``mj_step``, and emits to ``sink``:

- ``ArmState`` for each arm and ``ObjectPoses`` (task objects and ``<arm>_tip``) every
  ``1 / state_rate_hz`` seconds of simulated time,
- ``SimCheckpoint`` (``mj_getState(mjSTATE_INTEGRATION)`` and its sha256) every
  ``1 / checkpoint_rate_hz`` seconds,
- ``Event`` "grasp" / "release" / "perturbation" when they happen.

Determinism: the same scene, scenario and sequence of commands give bitwise identical states.
Weld relative poses are written into ``model.eq_data`` at grasp time, so restoring a checkpoint
into a fresh workspace reproduces the future only from a state without an active grasp.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping

import mujoco
import numpy as np

from sufia.errors import UnknownName
from sufia.records import ArmState, CameraFrame, Event, NullSink, ObjectPoses, RecordSink, SimCheckpoint
from sufia.sim.camera import Endoscope
from sufia.sim.controller import Controller
from sufia.sim.grasp import GraspChange, GraspManager
from sufia.sim.ik import ArmIK
from sufia.sim.perturbations import Perturbations
from sufia.sim.psm import JAW_OPEN, jaw_joint_names, joint_names, tip_site
from sufia.sim.scenario import Scenario
from sufia.sim.scene import Scene, model_bytes
from sufia.sim.types import Pose

_STATIC_OBJECTS = ("table", "tissue_pad")
_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


class Workspace:
    """One trial's simulation. ``home`` gives each arm's starting tip (x, y, z, yaw)."""

    state_rate_hz: float = 50.0
    checkpoint_rate_hz: float = 5.0

    def __init__(self, scene: Scene, scenario: Scenario, home: Mapping[str, tuple[float, float, float, float]]):
        self.scene = scene
        self.mjcf = scene.mjcf
        self.scene_sha256 = scene.sha256
        self.scenario = scenario
        self.arms = scene.arms
        self.model = scene.compile()
        self.model_bytes = model_bytes(self.model)  # as compiled, before any grasp writes eq_data
        self.data = mujoco.MjData(self.model)
        self.sink: RecordSink = NullSink()
        self._objects = {o.name: o for o in scene.objects if o.name not in _STATIC_OBJECTS and o.name not in self.arms}
        self._body_ids = {
            name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, o.body)
            for name, o in self._objects.items()
            if o.body is not None
        }
        self.perturbations = Perturbations.parse(scenario.perturbations, list(self._objects))
        self.grasp_mode = getattr(scenario, "grasp", "weld")
        self.grasp = GraspManager(self.model, scene, self.grasp_mode)
        self.camera = Endoscope(self.model, scene, hidden=set(self.perturbations.hidden))
        self.ik = {arm: ArmIK(self.model, arm) for arm in self.arms}
        self._index_arms()
        self._step_count = 0
        self._kinematics_stale = False
        for arm in self.arms:
            x, y, z, yaw = home[arm]
            q = self.ik[arm].solve_down((x, y, z), yaw)
            self.data.qpos[self._arm_qpos[arm]] = q
            self.data.ctrl[self._arm_act[arm]] = q
            half = JAW_OPEN / 2
            self.data.qpos[self._jaw_qpos[arm]] = half
            self.data.ctrl[self._jaw_act[arm]] = half
        self._jaw_command = {arm: JAW_OPEN for arm in self.arms}
        mujoco.mj_forward(self.model, self.data)
        self.controller = Controller(self)

    def _index_arms(self) -> None:
        m = self.model

        def qadr(names):
            return np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names])

        def dadr(names):
            return np.array([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names])

        def act(names):
            return np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{n}_act") for n in names])

        self._arm_qpos = {a: _contiguous(qadr(joint_names(a))) for a in self.arms}
        self._arm_dof = {a: _contiguous(dadr(joint_names(a))) for a in self.arms}
        self._jaw_qpos = {a: _contiguous(qadr(jaw_joint_names(a))) for a in self.arms}
        self._jaw_dof = {a: _contiguous(dadr(jaw_joint_names(a))) for a in self.arms}
        self._arm_act = {a: _contiguous(act(joint_names(a))) for a in self.arms}
        self._jaw_act = {a: _contiguous(act(jaw_joint_names(a))) for a in self.arms}
        self._tip_site = {a: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tip_site(a)) for a in self.arms}

    # --- time -------------------------------------------------------------------------------
    @property
    def sim_time(self) -> float:
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def step_count(self) -> int:
        return self._step_count

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps (the only place it advances)."""
        m, d = self.model, self.data
        state_every = max(1, round(1.0 / (self.state_rate_hz * m.opt.timestep)))
        checkpoint_every = max(1, round(1.0 / (self.checkpoint_rate_hz * m.opt.timestep)))
        left = int(n)
        while left > 0:
            # Steps before which nothing runs (no perturbation armed, the grasp rule idle) and that reach
            # no record go to mujoco in one call: the same integration, without the Python between steps.
            pending = self.perturbations.pending
            idle = 0 if pending else self.grasp.idle_updates()
            if idle:
                steps = min(left, idle, state_every - self._step_count % state_every,
                            checkpoint_every - self._step_count % checkpoint_every)
                self.grasp.skip_idle(steps)
                mujoco.mj_step(m, d, steps)
            else:
                steps = 1
                if pending:
                    self._apply_perturbations()
                for change in self.grasp.update(d, float(d.time)):
                    self._emit_grasp_change(change)
                mujoco.mj_step(m, d)
            left -= steps
            self._step_count += steps
            self._kinematics_stale = True
            if self._step_count % state_every == 0:
                self.emit_state()
            if self._step_count % checkpoint_every == 0:
                self.sink.emit(self.checkpoint())

    def _refresh(self) -> None:
        # After mj_step the derived positions describe the state before integration; recompute
        # them from qpos so poses are current (mj_step recomputes them anyway: no effect on physics).
        if self._kinematics_stale:
            mujoco.mj_kinematics(self.model, self.data)
            self._kinematics_stale = False

    # --- commands (used by the Controller) ----------------------------------------------------
    def set_arm_target(self, arm: str, q: np.ndarray) -> None:
        self.data.ctrl[self._arm_act[self.check_arm(arm)]] = q

    def arm_target(self, arm: str) -> np.ndarray:
        return self.data.ctrl[self._arm_act[self.check_arm(arm)]].copy()

    def set_jaw_command(self, arm: str, angle: float) -> None:
        """Command the jaw opening angle; closing arms the grasp, opening releases it."""
        arm = self.check_arm(arm)
        previous = self._jaw_command[arm]
        self._jaw_command[arm] = float(angle)
        self.data.ctrl[self._jaw_act[arm]] = float(angle) / 2
        # Closing: a new close command, or a repeated one while the jaw is still open wider.
        if angle < previous or angle < self.jaw_angle(arm) - 0.01:
            self.grasp.arm_close(arm)
        elif angle > previous:
            change = self.grasp.release(self.data, arm, "jaw opened")
            if change is not None:
                self._emit_grasp_change(change)

    def jaw_command(self, arm: str) -> float:
        return self._jaw_command[self.check_arm(arm)]

    # --- state --------------------------------------------------------------------------------
    def joint_positions(self, arm: str) -> np.ndarray:
        return self.data.qpos[self._arm_qpos[self.check_arm(arm)]].copy()

    def joint_velocities(self, arm: str) -> np.ndarray:
        return self.data.qvel[self._arm_dof[self.check_arm(arm)]].copy()

    def tip_pose(self, arm: str) -> Pose:
        self._refresh()
        sid = self._tip_site[self.check_arm(arm)]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.data.site_xmat[sid])
        return Pose(self.data.site_xpos[sid].copy(), quat)

    def tip_rotation(self, arm: str) -> np.ndarray:
        self._refresh()
        return self.data.site_xmat[self._tip_site[self.check_arm(arm)]].reshape(3, 3).copy()

    def jaw_angle(self, arm: str) -> float:
        return numpy_sum(self.data.qpos[self._jaw_qpos[self.check_arm(arm)]].tolist())

    def object_names(self) -> list[str]:
        return list(self._objects)

    def object_bodies(self) -> dict[str, str]:
        """Object name (its /tf frame) -> MJCF body name, for viewers that draw the scene from the MJCF."""
        return {name: o.body for name, o in self._objects.items() if o.body is not None}

    def object_pose(self, name: str) -> Pose:
        if name not in self._body_ids:
            raise UnknownName("object", name, sorted(self._body_ids))
        self._refresh()
        bid = self._body_ids[name]
        return Pose(self.data.xpos[bid].copy(), self.data.xquat[bid].copy())

    def object_rotation(self, name: str) -> np.ndarray:
        if name not in self._body_ids:
            raise UnknownName("object", name, sorted(self._body_ids))
        self._refresh()
        return self.data.xmat[self._body_ids[name]].reshape(3, 3).copy()

    def grasped_object(self, arm: str) -> str | None:
        return self.grasp.grips[self.check_arm(arm)].held

    def holders(self, obj: str) -> list[str]:
        """Arms currently holding ``obj``."""
        return self.grasp.holders(obj)

    def checkpoint(self) -> SimCheckpoint:
        size = mujoco.mj_stateSize(self.model, _STATE_SPEC)
        state = np.empty(size, dtype=np.float64)
        mujoco.mj_getState(self.model, self.data, state, _STATE_SPEC)
        return SimCheckpoint(  # type: ignore[call-arg]  # state= becomes state_f64le_b64 in its before-validator
            sim_time_s=self.sim_time, step=self._step_count, state=state, sha256=hashlib.sha256(state.tobytes()).hexdigest()
        )

    def render_preview(self, size: int):
        """A small colour image from the endoscope (the video stream's frames)."""
        self._refresh()
        return self.camera.preview_rgb(self.data, size)

    def render(self) -> CameraFrame:
        self._refresh()
        return self.camera.render(self.data, self.sim_time)

    def close(self) -> None:
        self.camera.close()

    def __enter__(self) -> Workspace:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- records ------------------------------------------------------------------------------
    def emit_state(self) -> None:
        """Emit ArmState for each arm and ObjectPoses now (also called by the recorder at start)."""
        self._refresh()
        d, t = self.data, self.sim_time
        poses = {}
        for arm in self.arms:
            sid = self._tip_site[arm]
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, d.site_xmat[sid])
            position = d.site_xpos[sid].copy()
            jaw_q = self._jaw_qpos[arm]
            self.sink.emit(
                ArmState(
                    arm=arm,
                    sim_time_s=t,
                    joint_names=joint_names(arm),
                    positions=d.qpos[self._arm_qpos[arm]].copy(),
                    velocities=d.qvel[self._arm_dof[arm]].copy(),
                    tip_position=position,
                    tip_quaternion=quat,
                    jaw_angle=numpy_sum(d.qpos[jaw_q].tolist()),
                    jaw_velocity=numpy_sum(d.qvel[self._jaw_dof[arm]].tolist()),
                )
            )
            poses[f"{arm}_tip"] = (position, quat)
        for name, bid in self._body_ids.items():
            poses[name] = (d.xpos[bid].copy(), d.xquat[bid].copy())
        self.sink.emit(ObjectPoses(sim_time_s=t, poses=poses))

    def _event(self, event: str, message: str, **detail) -> None:
        self.sink.emit(Event(event=event, message=message, detail=detail, sim_time_s=self.sim_time))

    def _emit_grasp_change(self, change: GraspChange) -> None:
        if change.engaged:
            self._event("grasp", f"{change.arm} grasped {change.obj}", arm=change.arm, object=change.obj, reason=change.reason)
        else:
            self._event(
                "release", f"{change.arm} released {change.obj}", arm=change.arm, object=change.obj, reason=change.reason, **change.detail
            )

    # --- perturbations --------------------------------------------------------------------------
    def _apply_perturbations(self) -> None:
        d = self.data
        for move in self.perturbations.moves:
            if move.fired:
                continue
            bid = self._body_ids[move.obj]
            tips = np.array([d.site_xpos[self._tip_site[a]] for a in self.arms])
            if np.min(np.linalg.norm(tips - d.xpos[bid], axis=1)) < move.trigger_distance:
                move.fired = True
                for arm in self.grasp.holders(move.obj):
                    change = self.grasp.release(d, arm, "object moved by perturbation")
                    if change is not None:  # holders() are holding it, so there is one
                        self._emit_grasp_change(change)
                self._teleport(move.obj, move.offset)
                self._event(
                    "perturbation",
                    f"moved {move.obj} by ({move.offset[0]:+.4f}, {move.offset[1]:+.4f}) m",
                    kind="move_object",
                    object=move.obj,
                    offset=list(move.offset),
                )
        for slip in self.perturbations.slips:
            if slip.fired:
                continue
            for arm in self.grasp.holders(slip.obj):
                if self.sim_time - self.grasp.grips[arm].engaged_at >= slip.after_s:
                    slip.fired = True
                    self._event("perturbation", f"{slip.obj} slipped out of {arm}", kind="grasp_slip", object=slip.obj, arm=arm)
                    change = self.grasp.release(d, arm, "grasp slip perturbation")
                    if change is not None:
                        self._emit_grasp_change(change)

    def _teleport(self, obj: str, offset: tuple[float, float]) -> None:
        m, d = self.model, self.data
        bid = self._body_ids[obj]
        jnt = int(m.body_jntadr[bid])
        if jnt < 0 or m.jnt_type[jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"object {obj!r} has no free joint to move")
        adr, dof = int(m.jnt_qposadr[jnt]), int(m.jnt_dofadr[jnt])
        d.qpos[adr] += offset[0]
        d.qpos[adr + 1] += offset[1]
        d.qvel[dof : dof + 6] = 0.0
        self._kinematics_stale = True

    def check_arm(self, arm: str) -> str:
        """``arm`` if this workspace has it, else UnknownName naming the arms it has."""
        if arm not in self.arms:
            raise UnknownName("arm", arm, self.arms)
        return arm


def _contiguous(addresses: np.ndarray) -> slice | np.ndarray:
    """A run of consecutive addresses as a slice (a view, read and written without numpy's fancy
    indexing: the same elements), others as they are."""
    values = addresses.tolist()
    if values and values == list(range(values[0], values[0] + len(values))):
        return slice(values[0], values[0] + len(values))
    return addresses


def numpy_sum(values: list[float]) -> float:
    """``float(np.sum(values))``, bit for bit; a pair (a jaw's two joints) without numpy's call overhead:
    numpy adds to the first element the rest summed from 0.0, so -0.0 + -0.0 gives 0.0 as numpy's does."""
    if len(values) == 2:
        return values[0] + (0.0 + values[1])
    return float(np.sum(values))
