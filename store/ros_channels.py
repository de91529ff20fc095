"""Viewer channels: ROS 2 messages that make a trial file open natively in Foxglove and RViz.

They are derived from the records as they are written (never emitted by components) and the reader
skips them (channel metadata ``sufia.record`` starts with ``viewer:``): the JSON and sensor channels
stay the source of truth, and replay never compares these.

- ``/tf_static``: world -> ``endoscope`` (REP 103 body frame: x forward, z up) -> ``endoscope_optical_frame``
  (x right, y down, z forward), which is the frame_id of the images and CameraInfo; written when the
  camera pose is first known and whenever it changes.
- ``/rosout`` (rcl_interfaces/msg/Log): one line per LLM request and answer, code block, API call
  and result, event and outcome, so Foxglove's Log panel reads as the trial's story.

The clock: log_time and header stamps are ``epoch_ns + sim_time_ns``, epoch = the trial's start
(TrialHeader.started_at), written first in the file as metadata ``sufia.clock``. Files without it
(0.1.0) have epoch 0. The epoch comes from the header, so the same records still give the same bytes.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import numpy as np

from sufia.records import ApiCall, ApiResult, CodeBlock, Event, LLMRequest, LLMResponse, TrialHeader, TrialOutcome

CLOCK_METADATA = "sufia.clock"
VIEWER_PREFIX = "viewer:"
TF_STATIC_TOPIC = "/tf_static"
ROSOUT_TOPIC = "/rosout"
LOG = "rcl_interfaces/msg/Log"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
OPTICAL_SUFFIX = "_optical_frame"
LOG_LINE_LIMIT = 4000  # characters of one /rosout line; the JSON record keeps the whole text
DEBUG, INFO, WARN, ERROR = 10, 20, 30, 40
# body (x forward, y left, z up) from optical (x right, y down, z forward)
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
OPTICAL_QUAT_XYZW = (-0.5, 0.5, -0.5, 0.5)


def optical_frame(camera_name: str) -> str:
    return camera_name + OPTICAL_SUFFIX


def camera_name_of(frame_id: str) -> str:
    """The camera a message's frame_id belongs to (images of 0.1.0 files name the camera itself)."""
    return frame_id[: -len(OPTICAL_SUFFIX)] if frame_id.endswith(OPTICAL_SUFFIX) else frame_id


def epoch_ns(header: TrialHeader) -> int:
    """The trial's start (started_at) as integer ns since 1970; imported trials keep their bag times (0)."""
    if header.imported:
        return 0
    started = datetime.fromisoformat(header.started_at.replace("Z", "+00:00"))
    if started.tzinfo is None:
        started = started.replace(tzinfo=UTC)
    delta = started - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


def clock_metadata(epoch: int) -> dict[str, str]:
    return {"epoch_ns": str(epoch), "log_time": "epoch_ns + sim_time_ns (header stamps too)"}


def read_epoch(metadata: dict[str, str] | None) -> int:
    return int(metadata["epoch_ns"]) if metadata and "epoch_ns" in metadata else 0


def quat_xyzw(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (w >= 0)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rotation, dtype=np.float64).reshape(-1))
    if q[0] < 0:
        q = -q
    return float(q[1]), float(q[2]), float(q[3]), float(q[0])


def camera_transforms(camera_name: str, world_from_optical: np.ndarray) -> list[tuple[str, str, np.ndarray, tuple]]:
    """(parent, child, translation, quaternion xyzw) of world -> camera body -> optical frame."""
    world_from_optical = np.asarray(world_from_optical, dtype=np.float64)
    world_from_body = world_from_optical[:3, :3] @ BODY_FROM_OPTICAL.T
    return [("world", camera_name, world_from_optical[:3, 3].copy(), quat_xyzw(world_from_body)),
            (camera_name, optical_frame(camera_name), np.zeros(3), OPTICAL_QUAT_XYZW)]


def _short(text: str, limit: int = LOG_LINE_LIMIT) -> str:
    return text if len(text) <= limit else text[:limit] + f"... [{len(text) - limit} more characters in the JSON record]"


def _compact(value: Any, limit: int = 200) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def log_line(record: Any) -> tuple[int, str, str] | None:
    """(level, logger name, text) of the /rosout line for a JSON record, or None for records that get none."""
    if isinstance(record, LLMRequest):
        last = record.messages[-1] if record.messages else None
        said = f"; last {last.role} message: {_short(last.content, 600)}" if last else ""
        return INFO, "sufia.llm", f"request #{record.call_index} to {record.model_id} ({len(record.messages)} messages){said}"
    if isinstance(record, LLMResponse):
        if record.error:
            return ERROR, "sufia.llm", f"response #{record.call_index}: no answer ({record.error})"
        return INFO, "sufia.llm", (f"response #{record.call_index} ({record.usage.completion_tokens} tokens, "
                                   f"{record.latency_s:.2f} s): {_short(record.text)}")
    if isinstance(record, CodeBlock):
        if not record.accepted:
            return WARN, "sufia.code", f"block {record.block_index} refused: {record.rejection}\n{_short(record.code)}"
        tail = f"\nexception: {_short(record.exception, 1000)}" if record.exception else ""
        return (WARN if record.exception else INFO), "sufia.code", f"block {record.block_index}:\n{_short(record.code)}{tail}"
    if isinstance(record, ApiCall):
        args = ", ".join(f"{k}={_compact(v, 80)}" for k, v in record.arguments.items())
        return DEBUG, "sufia.api", f"call {record.call_id}: {record.function}({args})"
    if isinstance(record, ApiResult):
        if record.error:
            return WARN, "sufia.api", f"call {record.call_id} {record.function} failed: {record.error}"
        printed = f" printed: {_short(record.printed, 600)}" if record.printed else ""
        return INFO, "sufia.api", f"call {record.call_id} {record.function} -> {_compact(record.result)}{printed}"
    if isinstance(record, Event):
        level = ERROR if record.event in ("error", "error_limit", "interrupted") else (
            WARN if record.event in ("verify_mismatch", "replan", "perturbation", "transfer_control") else INFO)
        return level, "sufia.event", f"{record.event}: {record.message}"
    if isinstance(record, TrialOutcome):
        level = INFO if record.success else WARN
        return level, "sufia.outcome", f"{record.outcome}: {record.reason}"
    return None


def segmentation_pixels(segmentation: np.ndarray) -> np.ndarray:
    """Instance ids as uint16 (16UC1, which Foxglove displays): the id itself, background (-1) = 65535."""
    ids = np.asarray(segmentation)
    if ids.size and (int(ids.max()) >= 0xFFFF or int(ids.min()) < -1):
        raise ValueError(f"segmentation ids must lie in [-1, 65534] for 16UC1, got [{ids.min()}, {ids.max()}]")
    return ids.astype("<u2")


def segmentation_ids(pixels: np.ndarray) -> np.ndarray:
    ids = pixels.astype(np.int32)
    ids[ids == 0xFFFF] = -1
    return ids


def stamp(log_time_ns: int) -> tuple[int, int]:
    return log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000

