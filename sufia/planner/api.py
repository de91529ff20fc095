"""The API library the LLM's code calls (the paper's detect_object, verify_object, gripper
motion, open/close, transfer_control), bound to one workspace and one perception module.

Every call is recorded (ApiCall before, ApiResult after), validates its arguments and answers
misuse with an error message the LLM can act on (an ApiError, which the sandbox reports back
as an exception). Robots are numbered as in the prompt: robot 0 = PSM1, robot 1 = PSM2.
"""

from __future__ import annotations

import functools
import io
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sufia.errors import ReachError, SufiaError
from sufia.perception.base import Detection, PerceptionModule
from sufia.perception.detections_text import format_detections
from sufia.perception.tracking import register
from sufia.records import ApiCall, ApiResult, CameraMeta, Event, FrameRecord, RecordSink

# Coordinates are metres; anything beyond this from the table origin is a unit mistake or a
# target far outside the surgical workspace.
WORKSPACE_LIMIT_M = 0.25
DEFAULT_VERIFY_TOLERANCE_M = 0.005
# How verify_object locates an object (recorded in the trial header's config, so a replay uses the
# method its trial was recorded with): "visible-box", the box of the visible part (sufia 0.1.0);
# "registered", for a partly hidden object, its visible points registered onto the last full view
# of it (sufia.perception.tracking), the visible box otherwise.
VERIFY_METHODS = ("registered", "visible-box")
DEFAULT_VERIFY_METHOD = "registered"
LEGACY_VERIFY_METHOD = "visible-box"  # trials whose header records no method
# API calls that command the robot or query perception: the paper's "planning steps".
PLANNING_STEP_FUNCTIONS = frozenset(
    {"detect_object", "verify_object", "move_gripper", "rotate_gripper", "open_gripper", "close_gripper"}
)


class ApiError(SufiaError):
    """Misuse of the API by the LLM's code; the message goes back to the LLM."""


@dataclass
class ApiState:
    """What the loop needs to know after a code block ran."""

    completed: bool = False
    transferred: bool = False
    transfer_reason: str = ""
    verify_mismatches: int = 0
    planning_steps: int = 0
    calls: int = 0
    current_call: int | None = None
    """The call_id of the API call running now (the frames it takes carry it)."""
    frames: int = 0
    last_detections: dict[str, list[Detection]] = field(default_factory=dict)
    full_views: dict[str, list[Detection]] = field(default_factory=dict)  # last unoccluded detections per name


class RobotAPI:
    def __init__(
        self,
        workspace,
        perception: PerceptionModule,
        sink: RecordSink,
        clock: Callable[[], float],
        verify_method: str = "registered",
    ):
        if verify_method not in VERIFY_METHODS:
            raise ValueError(f"unknown verify method {verify_method!r}; valid: {', '.join(VERIFY_METHODS)}")
        self.verify_method = verify_method
        self.workspace = workspace
        self.perception = perception
        self.sink = sink
        self.clock = clock
        self.state = ApiState()
        self.block_index = 0
        self.printer: Callable[[str], None] = print

    # ---- binding -------------------------------------------------------------------------
    def functions(self) -> dict[str, Callable[..., Any]]:
        """The names the LLM's code sees, each wrapped so that it is recorded."""
        exposed: dict[str, Callable[..., Any]] = {
            "detect_object": self.detect_object,
            "verify_object": self.verify_object,
            "move_gripper": self.move_gripper,
            "rotate_gripper": self.rotate_gripper,
            "open_gripper": self.open_gripper,
            "close_gripper": self.close_gripper,
            "transfer_control": self.transfer_control,
            "task_completed": self.task_completed,
        }
        return {name: self._recorded(name, fn) for name, fn in exposed.items()}

    def _recorded(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def call(*args, **kwargs):
            call_id = self.state.calls
            self.state.calls += 1
            self.state.current_call = call_id
            arguments = _describe_arguments(fn, args, kwargs)
            self.sink.emit(
                ApiCall(
                    call_id=call_id,
                    block_index=self.block_index,
                    function=name,
                    arguments=arguments,
                    sim_time_s=self.workspace.sim_time,
                    wall_time_s=self.clock(),
                )
            )
            if name in PLANNING_STEP_FUNCTIONS:
                self.state.planning_steps += 1
            buffer = io.StringIO()
            outer_printer = self.printer
            self.printer = lambda text: (buffer.write(text + "\n"), outer_printer(text))
            try:
                result = fn(*args, **kwargs)
            except SufiaError as exc:
                message = str(exc) if str(exc).startswith(f"{name}:") else f"{name}: {exc}"
                self._emit_result(call_id, name, None, buffer.getvalue(), message)
                raise ApiError(message) from None
            except TransferControl:
                self._emit_result(call_id, name, None, buffer.getvalue(), None)
                raise
            except Exception as exc:  # a bad argument that slipped past validation still gets recorded
                self._emit_result(call_id, name, None, buffer.getvalue(), f"{type(exc).__name__}: {exc}")
                raise
            finally:
                self.printer = outer_printer
                self.state.current_call = None
            self._emit_result(call_id, name, result, buffer.getvalue(), None)
            return result

        return call

    def _emit_result(self, call_id: int, name: str, result: Any, printed: str, error: str | None) -> None:
        self.sink.emit(
            ApiResult(
                call_id=call_id,
                function=name,
                result=result,
                printed=printed,
                error=error,
                sim_time_s=self.workspace.sim_time,
                wall_time_s=self.clock(),
            )
        )

    # ---- argument checks -----------------------------------------------------------------
    def _arm(self, robot: Any) -> str:
        if isinstance(robot, bool) or not isinstance(robot, (int, np.integer)):
            raise ApiError(f"robot must be an integer index (0 = PSM1, 1 = PSM2), got {robot!r}")
        arms = self.workspace.arms
        if not 0 <= int(robot) < len(arms):
            valid = ", ".join(f"{i} ({a})" for i, a in enumerate(arms))
            raise ApiError(f"robot {robot} does not exist in this task; valid robots: {valid}")
        return arms[int(robot)]

    @staticmethod
    def _position(value: Any, what: str) -> np.ndarray:
        try:
            point = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ApiError(f"{what} must be a list of 3 numbers [x, y, z] in metres, got {value!r}") from None
        if point.shape != (3,):
            raise ApiError(f"{what} must be a list of 3 numbers [x, y, z] in metres, got {value!r}")
        _check_finite(point, what)
        _check_metres(point, what)
        return point

    @staticmethod
    def _yaw(value: Any, what: str = "yaw") -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ApiError(f"{what} must be a number in radians, got {value!r}")
        if not math.isfinite(float(value)):
            raise ApiError(f"{what} must be finite, got {value!r}")
        if abs(float(value)) > 4 * math.pi:
            raise ApiError(f"{what} {value!r} is not a plausible angle in radians (degrees given?)")
        return float(value)

    # ---- perception ----------------------------------------------------------------------
    def _observe(self, name: str) -> list[Detection]:
        if not isinstance(name, str) or not name.strip():
            raise ApiError(f"object name must be a non-empty string, got {name!r}")
        frame = self.workspace.render()
        meta = CameraMeta(
            frame_index=self.state.frames,
            reason="perception",
            query=name,
            call_id=self.state.current_call,
            labels={int(k): v for k, v in frame.labels.items()},
            world_from_camera=np.asarray(frame.world_from_camera).tolist(),
            sim_time_s=frame.sim_time_s,
            wall_time_s=self.clock(),
        )
        self.state.frames += 1
        self.sink.emit(FrameRecord(frame=frame, meta=meta))
        detections = self.perception.detect(frame, name.strip())
        self.state.last_detections[name] = detections
        full = [d for d in detections if not d.partly_occluded]
        if full:
            self.state.full_views[name] = full
        return detections

    def _where(self, name: str, detection: Detection) -> tuple[np.ndarray, str]:
        """Where verify_object takes the object to be, and what to add to "observed at <box>"."""
        if self.verify_method == "visible-box" or not detection.partly_occluded:
            return detection.position, ""
        references = self.state.full_views.get(name, [])
        fits = [fit for fit in (register(detection, ref) for ref in references) if fit is not None]
        if not fits:
            return detection.position, ""
        best = min(fits, key=lambda fit: fit.residual_m)
        return best.position, (f"; partly hidden: the whole {name} is at {_fmt(best.position)} m "
                               "(its visible part registered onto an earlier full view)")

    def detect_object(self, name: str) -> None:
        """Print every instance of the named object; returns None."""
        detections = self._observe(name)
        self.printer(format_detections(name, detections))
        return None

    def verify_object(self, name: str, expected_position, tolerance: float = DEFAULT_VERIFY_TOLERANCE_M) -> bool:
        """Print and return whether the object is within tolerance of the expected position."""
        expected = self._position(expected_position, "expected_position")
        if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not 0 < tolerance <= 0.05:
            raise ApiError(f"tolerance must be a number of metres in (0, 0.05], got {tolerance!r}")
        detections = self._observe(name)
        if not detections:
            self._mismatch(name, expected, None, None, tolerance)
            self.printer(
                f"verify_object('{name}'): MISMATCH: no instance of '{name}' is visible; expected at "
                f"{_fmt(expected)} m. Re-plan from new observations or transfer control."
            )
            return False
        located = [self._where(name, d) for d in detections]
        distances = [float(np.linalg.norm(position - expected)) for position, _ in located]
        nearest = int(np.argmin(distances))
        (observed, how), distance = located[nearest], distances[nearest]
        seen = detections[nearest].position  # the visible box, printed first (offline replay reads it)
        if distance <= tolerance:
            self.sink.emit(
                Event(
                    event="verify_ok",
                    message=f"{name} within {distance * 1000:.1f} mm of expected",
                    detail={"object": name, "expected": expected.tolist(), "observed": observed.tolist(), "distance_m": distance},
                    sim_time_s=self.workspace.sim_time,
                    wall_time_s=self.clock(),
                )
            )
            self.printer(f"verify_object('{name}'): OK: observed at {_fmt(seen)} m{how}, {distance * 1000:.1f} mm from expected.")
            return True
        self._mismatch(name, expected, observed, distance, tolerance)
        self.printer(
            f"verify_object('{name}'): MISMATCH: observed at {_fmt(seen)} m{how}, {distance * 1000:.1f} mm from "
            f"expected {_fmt(expected)} m (tolerance {tolerance * 1000:.1f} mm). The plan must be revised."
        )
        return False

    def _mismatch(self, name, expected, observed, distance, tolerance) -> None:
        self.state.verify_mismatches += 1
        self.sink.emit(
            Event(
                event="verify_mismatch",
                message=f"{name} not where the plan expected",
                detail={
                    "object": name,
                    "expected": expected.tolist(),
                    "observed": None if observed is None else observed.tolist(),
                    "distance_m": distance,
                    "tolerance_m": tolerance,
                },
                sim_time_s=self.workspace.sim_time,
                wall_time_s=self.clock(),
            )
        )

    # ---- motion --------------------------------------------------------------------------
    def move_gripper(self, robot: int, waypoints) -> None:
        """Move the tool tip through [x, y, z] or [x, y, z, yaw] waypoints, in straight lines."""
        arm = self._arm(robot)
        if isinstance(waypoints, np.ndarray):
            waypoints = waypoints.tolist()
        if not isinstance(waypoints, (list, tuple)) or not waypoints:
            raise ApiError(f"waypoints must be a non-empty list of [x, y, z] or [x, y, z, yaw], got {waypoints!r}")
        if len(waypoints) in (3, 4) and all(isinstance(v, (int, float, np.floating)) for v in waypoints):
            raise ApiError("waypoints must be a list of points, e.g. [[x, y, z]], not a single point [x, y, z]")
        targets = []
        for index, waypoint in enumerate(waypoints):
            values = list(waypoint) if isinstance(waypoint, (list, tuple, np.ndarray)) else None
            if values is None or len(values) not in (3, 4):
                raise ApiError(f"waypoint {index} must be [x, y, z] or [x, y, z, yaw], got {waypoint!r}")
            position = self._position(values[:3], f"waypoint {index}")
            yaw = self._yaw(values[3], f"waypoint {index} yaw") if len(values) == 4 else None
            targets.append(tuple(position) + ((yaw,) if yaw is not None else ()))
        try:
            self.workspace.controller.move_through(arm, targets)
        except ReachError as exc:
            raise ApiError(str(exc)) from None

    def rotate_gripper(self, robot: int, yaw: float) -> None:
        arm = self._arm(robot)
        try:
            self.workspace.controller.rotate(arm, self._yaw(yaw))
        except ReachError as exc:
            raise ApiError(str(exc)) from None

    def open_gripper(self, robot: int) -> None:
        self.workspace.controller.open_jaw(self._arm(robot))

    def close_gripper(self, robot: int) -> None:
        self.workspace.controller.close_jaw(self._arm(robot))

    # ---- control flow --------------------------------------------------------------------
    def transfer_control(self, reason: str = "") -> None:
        """Stop autonomy and hand control to the surgeon."""
        reason = str(reason)
        self.state.transferred = True
        self.state.transfer_reason = reason
        self.sink.emit(
            Event(
                event="transfer_control",
                message=reason or "control handed back to the surgeon",
                detail={"reason": reason},
                sim_time_s=self.workspace.sim_time,
                wall_time_s=self.clock(),
            )
        )
        self.printer(f"transfer_control: control handed back to the surgeon ({reason or 'no reason given'}).")
        raise TransferControl(reason)

    def task_completed(self) -> None:
        self.state.completed = True
        self.printer("task_completed: the task is marked as completed.")


class TransferControl(BaseException):
    """Raised inside the LLM's code to stop the block at once when control is handed back.

    A BaseException, so the LLM's code cannot catch it (the sandbox returns it as the block's
    signal); not an error, the loop reads the API state.
    """


def _fmt(point: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4f}" for v in point) + "]"


def _check_finite(point: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(point)):
        raise ApiError(f"{what} contains NaN or infinity: {point.tolist()}")


def _check_metres(point: np.ndarray, what: str) -> None:
    if np.any(np.abs(point) > WORKSPACE_LIMIT_M):
        hint = " Coordinates are in metres; these look like millimetres." if np.any(np.abs(point) > 1.0) else ""
        raise ApiError(
            f"{what} {point.tolist()} is outside the surgical workspace (|x|, |y|, |z| <= {WORKSPACE_LIMIT_M} m).{hint}"
        )


def _describe_arguments(fn: Callable, args: tuple, kwargs: dict) -> dict[str, Any]:
    """Arguments by parameter name, JSON-able, as the LLM passed them."""
    import inspect

    try:
        bound = inspect.signature(fn).bind_partial(*args, **kwargs)
        items = dict(bound.arguments)
    except TypeError:
        items = {"args": list(args), **kwargs}
    return {key: _jsonable(value) for key, value in items.items()}


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)
