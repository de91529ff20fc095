"""One grasp-and-lift segment on a task's object, with a chosen jaw-yaw error and grasp-point offset.

The sensitivity bench (bench/grasp_sensitivity.py) and the grasp tests use it to ask the real
simulator whether a grasp holds, without running a whole trial: the tip is placed just above the
grasp point (joint state set by IK, no travel), descends, closes, then lifts (needle, shunt) or
pulls outward (vessel rim), and holds. A ``GraspProbe`` compiles the task's scene once and
restores the initial state for every grasp it tries.

Targets (the experts' grasps): a needle across its wire at the middle of its length; the vessel
rim 15 mm below its left point, closing across the wall; the shunt at its middle, closing across
its axis. ``yaw_error`` turns the jaws from that yaw; ``offset`` moves the grasp point along the
correct closing direction (off the wire, the wall or the shunt's axis).

A grasp succeeds when, in either grasp mode, (1) the jaws closed around the object: the descent
brought the tip to within ``REACH_TOLERANCE`` of the grasp point, or, where the object stopped
the descent between the jaws (a wall taller than the jaws are long, which stiff jaws cannot
swallow), both jaws touch it with their inner faces and neither rests at its opening limit
(``WEDGED_MARGIN``): jaws that stop short on their tips or wedged open at their limit rest on the
object instead of squeezing it; (2) the grasp manager holds the object at the end, and (3) the
object's material point that was at the tip when the jaws closed is still there after the lift
(it was lifted with the jaws and is still between them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from sufia.sim import grasp_rule
from sufia.sim.psm import JAW_LIMITS, JAW_OPEN
from sufia.tasks.base import get_task

PROBES = ("needle", "vessel_rim", "shunt")
START_ABOVE = 0.005  # m: the tip starts this far above the top of the object at the grasp point
DESCENT_SPEED = 0.015
LIFT = 0.025  # m: needle and shunt are lifted this far
PULL = 0.005  # m: the vessel rim is pulled this far outward (-x), the task's motion...
RIM_LIFT = 0.002  # m: ...then this far up, which pushing with a jaw cannot do
HOLD_S = 0.3
HELD_TOLERANCE = 0.0015  # m: the object's material point at the grasp must have followed the tip within this
# m: the descent must bring the tip this close to the grasp point. Jaws that stop short (landed on the
# object, or wedged open on it at their opening limit) rest on it rather than around it: whatever they
# then drag along, pressed from above, is pushed, not held between them.
REACH_TOLERANCE = 0.0015
# rad: a jaw within this of its opening limit after the close is wedged open by the object, not squeezing it.
WEDGED_MARGIN = 0.02


@dataclass(frozen=True)
class ProbeResult:
    success: bool  # the object is held at the end and followed the jaws
    engaged: bool  # a grasp engaged at some point
    slipped: bool  # an engaged grasp was lost without the jaw opening
    reason: str
    slip: dict | None = None  # the slip's release event: sim time and detail


def task_for(probe: str) -> str:
    return {"needle": "needle_lift", "vessel_rim": "vessel_dilation", "shunt": "shunt_insertion"}[probe]


class GraspProbe:
    """Compiled once for (probe, seed, variant, grasp mode); ``run`` tries one grasp from the start state."""

    def __init__(self, probe: str, seed: int, variant: str | None = None, grasp: str = "weld"):
        self.probe = probe
        self.task = get_task(task_for(probe))
        scenario = replace(self.task.sample_scenario(seed, variant if probe == "needle" else None), grasp=grasp)
        self.ws = self.task.build(scenario)
        self.arm = self.task.arms[0]
        self.point, self.yaw, self.top = self._target()
        self._initial = mujoco.MjData(self.ws.model)
        mujoco.mj_copyData(self._initial, self.ws.model, self.ws.data)

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> GraspProbe:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _target(self) -> tuple[np.ndarray, float, float]:
        ws = self.ws
        if self.probe == "needle":
            from sufia.tasks.needle_scene import GRASP_DEPTH, grasp_target
            from sufia.tasks.needles import needle_spec

            spec = needle_spec(ws.scenario.variant)
            point, yaw = grasp_target(ws, spec, 0.5)
            return point - np.array([0.0, 0.0, GRASP_DEPTH]), yaw, float(point[2] + spec.wire_radius)
        if self.probe == "vessel_rim":
            from sufia.tasks.vessel_dilation import GRASP_BELOW_LEFT_POINT, VesselDilation

            assert isinstance(self.task, VesselDilation)  # task_for("vessel_rim")
            left = self.task.state(ws).left_point()
            return left - np.array([0.0, 0.0, GRASP_BELOW_LEFT_POINT]), 0.0, float(left[2])
        from sufia.sim.phantoms import yaw_closing_along
        from sufia.sim.tubes import ShuntState
        from sufia.tasks.shunt_insertion import ShuntInsertion

        assert isinstance(self.task, ShuntInsertion)  # task_for() of the remaining probes
        _, tube = self.task.geometries(ws)
        state = ShuntState(ws.model, ws.data, tube)
        middle, axis = state.centre(), state.axis_direction()
        return middle, yaw_closing_along(np.array([-axis[1], axis[0]])), float(middle[2] + 0.0015)

    def _reset(self) -> None:
        ws = self.ws
        mujoco.mj_copyData(ws.data, ws.model, self._initial)
        ws.grasp.reset()
        ws.data.eq_active[:] = 0

    def run(self, yaw_error: float = 0.0, offset: float = 0.0) -> ProbeResult:
        """Grasp with the jaws turned ``yaw_error`` rad and the point moved ``offset`` m off the object."""
        self._reset()
        ws, arm = self.ws, self.arm
        closing = np.array([math.cos(self.yaw), math.sin(self.yaw), 0.0])
        point = self.point + offset * closing
        yaw = self.yaw + yaw_error
        start = np.array([point[0], point[1], self.top + START_ABOVE])
        q = ws.ik[arm].solve_down(start, yaw, ws.arm_target(arm))
        ws.data.qpos[ws._arm_qpos[arm]] = q
        ws.data.qvel[:] = 0.0
        ws.set_arm_target(arm, q)
        ws.set_jaw_command(arm, JAW_OPEN)
        ws.data.qpos[ws._jaw_qpos[arm]] = JAW_OPEN / 2
        mujoco.mj_forward(ws.model, ws.data)
        events = _EventLog()
        ws.sink = events
        c = ws.controller
        c.move_to(arm, tuple(point), yaw, speed=DESCENT_SPEED)
        ws._refresh()
        self.last_reach_error = float(np.linalg.norm(ws.tip_pose(arm).position - point))
        c.close_jaw(arm)
        closed_on = self._closed_on_it()
        tip_before = ws.tip_pose(arm).position
        body = self._body()
        rotation, origin = ws.data.xmat[body].reshape(3, 3).copy(), ws.data.xpos[body].copy()
        local = rotation.T @ (tip_before - origin)  # the material point of the object at the tip
        if self.probe == "vessel_rim":
            c.move_through(arm, [(point[0] - PULL, point[1], point[2]), (point[0] - PULL, point[1], point[2] + RIM_LIFT)])
        else:
            c.move_to(arm, (point[0], point[1], point[2] + LIFT))
        c.hold(HOLD_S)
        ws._refresh()
        moved_tip = ws.tip_pose(arm).position - tip_before
        now = ws.data.xpos[body] + ws.data.xmat[body].reshape(3, 3) @ local
        moved_object = now - tip_before
        held = ws.grasped_object(arm) is not None
        followed = float(np.linalg.norm(moved_object - moved_tip)) < HELD_TOLERANCE
        engaged = events.count("grasp") > 0
        slipped = events.count("release") > 0
        reached = self.last_reach_error <= REACH_TOLERANCE or closed_on
        if not reached:
            reason = (f"not grasped: the jaws stopped {self.last_reach_error * 1e3:.1f} mm from the grasp point, resting on the "
                      "object instead of closing around it")
        elif held and followed:
            reason = "held"
        elif slipped:
            reason = "slipped"
        elif not engaged:
            grip = ws.grasp.grips[arm]
            why = grip.pushed or (grip.last_assessment.reason if grip.last_assessment is not None else None)
            reason = "not grasped: " + (why or "the jaws never touched it on both sides")
        else:
            reason = "held but the object did not follow the jaws"
        slip = events.first("release")
        return ProbeResult(reached and held and followed, engaged, slipped, reason,
                           None if slip is None else {"sim_time_s": slip.sim_time_s, **slip.detail})

    def _closed_on_it(self) -> bool:
        """Whether the jaws, however far the descent got, close on the object between their inner faces."""
        ws, arm = self.ws, self.arm
        if np.any(ws.data.qpos[ws._jaw_qpos[arm]] >= JAW_LIMITS[1] / 2 - WEDGED_MARGIN):
            return False
        index = ws.grasp.object_names.index(self.probe)
        for jaw, contacts in enumerate(ws.grasp.jaw_object_contacts(ws.data, arm, index)):
            described = [grasp_rule.jaw_contact(ws.model, ws.data, jaw, geom, i) for i, geom in contacts]
            if not any(c.where == "inner face" for c in described):
                return False
        return True

    def _body(self) -> int:
        return self.ws._body_ids[self.probe]


class _EventLog:
    def __init__(self):
        self.events: list = []

    def emit(self, record) -> None:
        if getattr(record, "kind", None) == "event":
            self.events.append(record)

    def count(self, name: str) -> int:
        return sum(e.event == name for e in self.events)

    def first(self, name: str):
        return next((e for e in self.events if e.event == name), None)
