"""Cartesian control of the PSM tool tips: straight-line moves at bounded speed, gripper pointing
down, jaw yaw about world z; open / close the jaw; hold.

Every move is planned completely before the arm moves: the straight line (and the yaw, turned the
short way) is sampled every ``CONTROL_PERIOD`` seconds and each sample is solved by IK. If any
sample is unreachable the move raises ReachError naming the arm and the target, and the arm stays
where it was. Time advances only through ``Workspace.step``.

Yaw: jaws are symmetric, so yaw and yaw + pi are the same grasp; a commanded yaw is reached by
whichever of the two is the shorter turn from the current one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from sufia.errors import ReachError, UsageError
from sufia.sim.ik import format_target
from sufia.sim.psm import ARM_LIMITS, JAW_CLOSED, JAW_OPEN

if TYPE_CHECKING:
    from sufia.sim.workspace import Workspace

DEFAULT_SPEED = 0.03  # m/s along the line
MAX_SPEED = 0.10
ROTATION_SPEED = 1.5  # rad/s of jaw yaw
CONTROL_PERIOD = 0.01  # s between IK samples / actuator target updates
SETTLE_TOLERANCE = 5e-5  # m: a move ends once the tip is this close to its target,
SETTLE_JOINT_TOLERANCE = 1e-3  # rad (or m) from every joint target (orientation settled too)...
SETTLE_MAX_S = 0.5  # ...or after this long
JAW_CLOSE_S = 0.4
JAW_OPEN_S = 0.3
MAX_ROLL_STEP = 1.0  # rad between control samples; more means the IK wrapped the roll around


def _wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _as_position(value, what: str) -> np.ndarray:
    try:
        position = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise UsageError(f"{what} must be three numbers (x, y, z) in metres, got {value!r}") from None
    if not np.all(np.isfinite(position)):
        raise UsageError(f"{what} must be finite, got {value!r}")
    return position


class Controller:
    def __init__(self, workspace: Workspace, speed: float = DEFAULT_SPEED):
        self.ws = workspace
        self.speed = speed
        self._ticks = max(1, round(CONTROL_PERIOD / workspace.timestep))

    # --- queries ------------------------------------------------------------------------------
    def commanded_tip(self, arm: str) -> tuple[np.ndarray, float]:
        """Tip position and yaw the arm is commanded to (exact, from the joint targets)."""
        position, rotation = self.ws.ik[arm].forward(self.ws.arm_target(arm))
        return position, math.atan2(rotation[1, 0], rotation[0, 0])

    def solve_ik(self, arm: str, position, yaw: float | None = None) -> np.ndarray:
        """Joint vector putting ``arm``'s tip at ``position`` pointing down with ``yaw``
        (current yaw when None). Raises ReachError naming the arm and target."""
        target = _as_position(position, "target")
        seed = self.ws.arm_target(arm)
        _, current_yaw = self.commanded_tip(arm)
        yaw = current_yaw if yaw is None else self._nearest_equivalent_yaw(float(yaw), current_yaw)
        return self._solve(arm, target, yaw, seed)

    # --- motion -------------------------------------------------------------------------------
    def move_to(self, arm: str, position, yaw: float | None = None, speed: float | None = None) -> None:
        """Straight line to ``position`` at ``speed`` m/s (default 0.03), turning to ``yaw``."""
        self.move_through(arm, [tuple(_as_position(position, "target")) + (() if yaw is None else (float(yaw),))], speed)

    def move_through(self, arm: str, waypoints: Sequence[Sequence[float]], speed: float | None = None) -> None:
        """Straight lines through ``waypoints``, each (x, y, z) or (x, y, z, yaw)."""
        self.ws.check_arm(arm)
        speed = self._speed(speed)
        if len(waypoints) == 0:
            raise UsageError("move_through needs at least one waypoint")
        position, yaw = self.commanded_tip(arm)
        q = self.ws.arm_target(arm)
        plan: list[np.ndarray] = []
        for index, waypoint in enumerate(waypoints):
            if len(waypoint) not in (3, 4):
                raise UsageError(f"waypoint #{index} {waypoint!r} must be (x, y, z) or (x, y, z, yaw)")
            target = _as_position(waypoint[:3], f"waypoint #{index}")
            target_yaw = yaw if len(waypoint) == 3 else self._nearest_equivalent_yaw(float(waypoint[3]), yaw)
            try:
                segment = self._plan_segment(arm, q, position, yaw, target, target_yaw, speed)
            except ReachError as exc:
                if len(waypoint) == 3 or "roll" not in str(exc):
                    raise
                # The short turn would wind the tool roll past its limit: turn the long way.
                target_yaw += math.pi if target_yaw < yaw else -math.pi
                segment = self._plan_segment(arm, q, position, yaw, target, target_yaw, speed)
            plan.extend(segment)
            q = segment[-1] if segment else q
            position, yaw = target, target_yaw
        self._execute(arm, plan, position)

    def rotate(self, arm: str, yaw: float) -> None:
        position, _ = self.commanded_tip(arm)
        self.move_to(arm, position, yaw)

    def open_jaw(self, arm: str) -> None:
        self.ws.set_jaw_command(arm, JAW_OPEN)
        self.ws.step(round(JAW_OPEN_S / self.ws.timestep))

    def close_jaw(self, arm: str) -> None:
        self.ws.set_jaw_command(arm, JAW_CLOSED)
        self.ws.step(round(JAW_CLOSE_S / self.ws.timestep))

    def hold(self, seconds: float) -> None:
        if not seconds >= 0:
            raise UsageError(f"hold time must be >= 0 seconds, got {seconds!r}")
        self.ws.step(round(seconds / self.ws.timestep))

    # --- internals ----------------------------------------------------------------------------
    def _speed(self, speed: float | None) -> float:
        speed = self.speed if speed is None else speed
        if not 0 < speed <= MAX_SPEED:
            raise UsageError(f"speed {speed!r} m/s out of range (0, {MAX_SPEED}]")
        return float(speed)

    @staticmethod
    def _nearest_equivalent_yaw(yaw: float, current: float) -> float:
        """yaw or yaw + pi (the same grasp), as the shorter turn from ``current``, unwrapped."""
        delta = _wrap(yaw - current)
        if delta > math.pi / 2:
            delta -= math.pi
        elif delta < -math.pi / 2:
            delta += math.pi
        return current + delta

    def _solve(self, arm: str, target: np.ndarray, yaw: float, seed: np.ndarray) -> np.ndarray:
        return self.ws.ik[arm].solve_down(target, yaw, seed)

    def _plan_segment(self, arm, q0, start, start_yaw, target, target_yaw, speed) -> list[np.ndarray]:
        # The end point first, so an unreachable target is reported as such.
        self._solve(arm, target, target_yaw, q0)
        distance = float(np.linalg.norm(target - start))
        duration = max(distance / speed, abs(target_yaw - start_yaw) / ROTATION_SPEED)
        samples = max(1, math.ceil(duration / CONTROL_PERIOD - 1e-9))
        plan: list[np.ndarray] = []
        q = q0
        # Sample i at s = i / samples, the analytic IK of all samples at once (bit for bit the per-sample solve).
        fractions = np.arange(1, samples + 1) / samples
        points = start + fractions[:, None] * (target - start)
        path = self.ws.ik[arm].plan_down(points, start_yaw + fractions * (target_yaw - start_yaw))
        for i, point in enumerate(points):
            try:
                q = path.solve(i, q)
            except ReachError as exc:
                raise ReachError(
                    f"{arm} cannot move to target {format_target(target, target_yaw)}: the straight path leaves "
                    f"the reachable workspace at {format_target(point)} ({exc})"
                ) from None
            if plan and abs(q[3] - plan[-1][3]) > MAX_ROLL_STEP:
                raise ReachError(
                    f"{arm} cannot move to target {format_target(target, target_yaw)}: the tool roll would pass its "
                    f"limit (+/-{ARM_LIMITS[3][1]:g} rad) on the way"
                )
            plan.append(q)
        return plan

    def _execute(self, arm: str, plan: list[np.ndarray], final_position: np.ndarray) -> None:
        for q in plan:
            self.ws.set_arm_target(arm, q)
            self.ws.step(self._ticks)
        waited = 0.0
        while waited < SETTLE_MAX_S:
            position_error = np.linalg.norm(self.ws.tip_pose(arm).position - final_position)
            joint_error = np.abs(self.ws.joint_positions(arm) - self.ws.arm_target(arm)).max()
            if position_error < SETTLE_TOLERANCE and joint_error < SETTLE_JOINT_TOLERANCE:
                break
            self.ws.step(self._ticks)
            waited += CONTROL_PERIOD
