"""How each record becomes MCAP messages, and back.

JSON records (SimCheckpoint among them): one message on their Topic, message encoding ``json``,
the pydantic model's JSON Schema as channel schema, named ``sufia.<kind>``. Sensor records: ROS 2
messages serialized as CDR with rosbags' Humble type store, schema encoding ``ros2msg`` (Foxglove
and ROS tools read them as they are).

Every channel carries the metadata key ``sufia.record`` naming the record kind and the part it
holds (:mod:`sufia.records.names`), so the reader can reassemble multi-message records (ArmState,
FrameRecord) without guessing. Files of format 1 named them by class; the reader maps those names.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from typing import Any, cast

import numpy as np
from numpy.typing import DTypeLike
from rosbags.typesys import Stores, get_typestore

from sufia.records import (
    JSON_KINDS,
    JSON_TOPICS,
    RECORD_TYPES,
    ArmState,
    CameraFrame,
    CameraIntrinsics,
    CameraMeta,
    FrameRecord,
    JsonRecord,
    Kind,
    ObjectPoses,
    Record,
    Topic,
    kind_of,
)
from sufia.records.canonical import json_fallback
from sufia.records.names import (
    CAMERA_INFO,
    CDR,
    IMAGE,
    JOINT_STATE,
    JSON,
    JSONSCHEMA,
    POSE_STAMPED,
    RECORD_KEY,
    ROS2MSG,
    SCHEMA_PREFIX,
    TF_MESSAGE,
    WORLD_FRAME,
    canonical_record_key,
    record_key_kind,
)
from sufia.store import cdr_pack
from sufia.store.errors import RecorderError
from sufia.store.ros_channels import VIEWER_PREFIX, camera_name_of, optical_frame, segmentation_ids, segmentation_pixels

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)


@dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema_name: str
    schema_encoding: str  # "jsonschema" | "ros2msg"
    schema_data: bytes
    message_encoding: str  # "json" | "cdr"
    record: str  # value of the channel metadata key sufia.record

    @property
    def metadata(self) -> dict[str, str]:
        return {RECORD_KEY: self.record}


@cache
def json_channel(cls: type[JsonRecord]) -> ChannelSpec:
    kind = kind_of(cls)
    schema = json.dumps(cls.model_json_schema(), sort_keys=True).encode()
    return ChannelSpec(JSON_TOPICS[cls], SCHEMA_PREFIX + kind, JSONSCHEMA, schema, JSON, kind)


@cache
def ros_channel(topic: str, msgtype: str, record: str) -> ChannelSpec:
    msgdef, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return ChannelSpec(topic, msgtype, ROS2MSG, msgdef.encode(), CDR, record)


def _not_a_record(record: Any) -> RecorderError:
    return RecorderError(f"cannot record {type(record).__name__!r}: not a record type of sufia.records")


def record_sim_time(record: Record) -> float:
    if type(record) in _TIMED_TYPES:  # the exact record classes, without isinstance (ABC checks for pydantic's)
        return float(record.sim_time_s)  # type: ignore[union-attr]  # FrameRecord is not one of them
    if not isinstance(record, RECORD_TYPES):
        raise _not_a_record(record)
    if isinstance(record, FrameRecord):
        return record.frame.sim_time_s
    return float(record.sim_time_s)


_TIMED_TYPES = frozenset((*JSON_TOPICS, ArmState, ObjectPoses))


def _msg(typename: str, **fields: Any) -> Any:
    return TYPESTORE.types[typename](**fields)


def _header(log_time_ns: int, frame_id: str) -> Any:
    stamp = _msg("builtin_interfaces/msg/Time", sec=log_time_ns // 1_000_000_000, nanosec=log_time_ns % 1_000_000_000)
    return _msg("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


def _cdr(message: Any, typename: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(message, typename))


def _image(log_time_ns: int, frame_id: str, pixels: np.ndarray, encoding: str) -> bytes:
    return cdr_pack.image(log_time_ns, frame_id, pixels, encoding)


def _camera_info(log_time_ns: int, frame_id: str, k: CameraIntrinsics) -> bytes:
    roi = _msg("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    message = _msg(
        CAMERA_INFO, header=_header(log_time_ns, frame_id), height=k.height, width=k.width,
        distortion_model="plumb_bob", d=np.zeros(5),
        k=np.array([k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1], dtype=np.float64),
        r=np.eye(3).reshape(-1),
        p=np.array([k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0], dtype=np.float64),
        binning_x=0, binning_y=0, roi=roi,
    )
    return _cdr(message, CAMERA_INFO)


def encode_messages(record: Record, log_time_ns: int) -> list[tuple[ChannelSpec, bytes]]:
    """The messages a record becomes, in the order they are written, all built before any is written."""
    encoder = _ENCODERS.get(type(record))
    if encoder is not None:
        return encoder(record, log_time_ns)
    if isinstance(record, JsonRecord):
        return _encode_json(record, log_time_ns)
    for cls, encoder in _ENCODERS.items():  # subclasses of the record types
        if isinstance(record, cls):
            return encoder(record, log_time_ns)
    raise _not_a_record(record)


def _encode_json(record: JsonRecord, _log_time_ns: int) -> list[tuple[ChannelSpec, bytes]]:
    return [(json_channel(type(record)), record.model_dump_json(fallback=json_fallback).encode())]


def _encode_poses(record: ObjectPoses, log_time_ns: int) -> list[tuple[ChannelSpec, bytes]]:
    return [(_tf_channel(), cdr_pack.tf_poses(log_time_ns, WORLD_FRAME, record.poses))]


@cache
def _tf_channel() -> ChannelSpec:
    return ros_channel(Topic.TF, TF_MESSAGE, Kind.OBJECT_POSES)


@cache
def _arm_channels(arm: str) -> tuple[ChannelSpec, ChannelSpec, ChannelSpec]:
    """An arm's measured_js, measured_cp and jaw channels (built once: ArmState is written at 50 Hz)."""
    return (ros_channel(Topic.measured_js(arm), JOINT_STATE, f"{Kind.ARM_STATE}:js:{arm}"),
            ros_channel(Topic.measured_cp(arm), POSE_STAMPED, f"{Kind.ARM_STATE}:cp:{arm}"),
            ros_channel(Topic.jaw_measured_js(arm), JOINT_STATE, f"{Kind.ARM_STATE}:jaw:{arm}"))


def _encode_arm(state: ArmState, log_time_ns: int) -> list[tuple[ChannelSpec, bytes]]:
    """measured_js (no effort), measured_cp in the world frame, jaw/measured_js (cdr_pack.arm_state)."""
    arm = state.arm
    js_channel, cp_channel, jaw_channel = _arm_channels(arm)
    js, cp, jaw = cdr_pack.arm_state(log_time_ns, arm, WORLD_FRAME, tuple(state.joint_names), state.positions,
                                     state.velocities, state.tip_position, state.tip_quaternion, state.jaw_angle,
                                     state.jaw_velocity)
    return [(js_channel, js), (cp_channel, cp), (jaw_channel, jaw)]


_FRAME_PART = {part: f"{Kind.CAMERA_FRAME}:{part}" for part in ("color", "depth", "segmentation", "camera_info")}


def _encode_frame(record: FrameRecord, log_time_ns: int) -> list[tuple[ChannelSpec, bytes]]:
    return list(_frame_messages(record, log_time_ns))


def _frame_messages(record: FrameRecord, log_time_ns: int) -> Iterator[tuple[ChannelSpec, bytes]]:
    frame = record.frame
    name = optical_frame(frame.camera_name)  # images and CameraInfo live in the optical frame of /tf_static
    yield ros_channel(Topic.COLOR, IMAGE, _FRAME_PART["color"]), _image(log_time_ns, name, np.asarray(frame.rgb, np.uint8), "rgb8")
    yield ros_channel(Topic.DEPTH, IMAGE, _FRAME_PART["depth"]), _image(log_time_ns, name, np.asarray(frame.depth, "<f4"), "32FC1")
    # 16UC1 (Foxglove displays it; 32SC1 it does not): pixel = instance id of CameraMeta.labels, 65535 = none
    yield (ros_channel(Topic.SEGMENTATION, IMAGE, _FRAME_PART["segmentation"]),
           _image(log_time_ns, name, segmentation_pixels(frame.segmentation), "16UC1"))
    yield ros_channel(Topic.CAMERA_INFO, CAMERA_INFO, _FRAME_PART["camera_info"]), _camera_info(log_time_ns, name, frame.intrinsics)
    yield json_channel(CameraMeta), record.meta.model_dump_json().encode()


_ENCODERS: dict[type, Any] = {ArmState: _encode_arm, ObjectPoses: _encode_poses, FrameRecord: _encode_frame}


# ---------------------------------------------------------------- decoding


@dataclass(frozen=True)
class RosMessage:
    """A message that is not part of a sufia record (e.g. a topic of an imported bag)."""

    topic: str
    msgtype: str
    log_time_ns: int
    message: Any


def stamp_seconds(header: Any) -> float:
    return (header.stamp.sec * 1_000_000_000 + header.stamp.nanosec) / 1e9


def _quat_wxyz(q: Any) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z], dtype=np.float64)


_IMAGE_DTYPES: dict[str, tuple[DTypeLike, int]] = {"rgb8": (np.uint8, 3), "32FC1": (np.dtype("<f4"), 1), "32SC1": (np.dtype("<i4"), 1),
                 "16UC1": (np.dtype("<u2"), 1), "mono16": (np.dtype("<u2"), 1)}


def image_pixels(message: Any) -> np.ndarray:
    dtype, channels = _IMAGE_DTYPES[message.encoding]
    pixels = np.frombuffer(bytes(message.data), dtype=dtype)
    shape = (message.height, message.width, channels) if channels > 1 else (message.height, message.width)
    return pixels.reshape(shape).copy()


def _segmentation(message: Any) -> np.ndarray:
    pixels = image_pixels(message)
    return segmentation_ids(pixels) if message.encoding in ("16UC1", "mono16") else pixels.astype(np.int32)


def _deserialize(data: bytes, msgtype: str) -> Any:
    """The state-rate messages through cdr_pack's reader (the same values, several times faster), else rosbags
    (which builds message classes at run time)."""
    message = cdr_pack.read(data, msgtype)
    return TYPESTORE.deserialize_cdr(data, msgtype) if message is None else message


class RecordAssembler:
    """Turns messages read in file order back into records, in emission order."""

    def __init__(self, epoch_ns: int = 0) -> None:
        self.epoch_ns = epoch_ns  # log_time and stamps are epoch + sim time (0 in 0.1.0 files)
        self._arm_parts: dict[str, dict[str, Any]] = {}
        self._frame_parts: dict[str, Any] = {}

    def _sim_s(self, header: Any) -> float:
        return (header.stamp.sec * 1_000_000_000 + header.stamp.nanosec - self.epoch_ns) / 1e9

    def feed(self, record_key: str | None, topic: str, msgtype: str, message_encoding: str, log_time_ns: int,
             data: bytes) -> Record | RosMessage | None:
        """The completed record this message finishes, or None while a record is still partial.

        ``record_key`` is the channel's ``sufia.record`` metadata, canonical (format 2) or not."""
        if record_key and record_key.startswith(VIEWER_PREFIX):
            return None  # derived for viewers; the records they come from are the source of truth
        if not record_key:
            message = TYPESTORE.deserialize_cdr(data, msgtype) if message_encoding == CDR and msgtype in TYPESTORE.types else data
            return RosMessage(topic, msgtype, log_time_ns, message)
        record_key = canonical_record_key(record_key)
        kind = record_key_kind(record_key)
        cls = JSON_KINDS.get(kind)
        if cls is not None:
            record = cls.model_validate_json(data)
            if isinstance(record, CameraMeta) and self._frame_parts:
                return self._finish_frame(record)
            return cast(Record, record)  # JSON_KINDS holds classes of Record only
        if kind == Kind.OBJECT_POSES:
            tf: Any = _deserialize(data, msgtype)
            poses = {
                t.child_frame_id: (np.array([t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]),
                                   _quat_wxyz(t.transform.rotation))
                for t in tf.transforms
            }
            return ObjectPoses((log_time_ns - self.epoch_ns) / 1e9, poses)
        if kind == Kind.ARM_STATE:
            _, part, arm = record_key.split(":", 2)
            parts = self._arm_parts.setdefault(arm, {})
            parts[part] = _deserialize(data, msgtype)
            if part != "jaw" or not {"js", "cp"} <= parts.keys():
                return None
            self._arm_parts.pop(arm)
            js, cp, jaw = parts["js"], parts["cp"], parts["jaw"]
            position = cp.pose.position
            return ArmState(
                arm=arm, sim_time_s=self._sim_s(js.header), joint_names=tuple(js.name),
                positions=np.array(js.position, dtype=np.float64), velocities=np.array(js.velocity, dtype=np.float64),
                tip_position=np.array([position.x, position.y, position.z]),
                tip_quaternion=_quat_wxyz(cp.pose.orientation),
                jaw_angle=float(jaw.position[0]), jaw_velocity=float(jaw.velocity[0]) if len(jaw.velocity) else 0.0,
            )
        if kind == Kind.CAMERA_FRAME:
            self._frame_parts[record_key.split(":", 1)[1]] = TYPESTORE.deserialize_cdr(data, msgtype)
            return None
        message = TYPESTORE.deserialize_cdr(data, msgtype) if message_encoding == CDR and msgtype in TYPESTORE.types else data
        return RosMessage(topic, msgtype, log_time_ns, message)

    def _finish_frame(self, meta: CameraMeta) -> FrameRecord | CameraMeta:
        parts, self._frame_parts = self._frame_parts, {}
        if not {"color", "depth", "segmentation", "camera_info"} <= parts.keys():
            return meta
        info = parts["camera_info"]
        intrinsics = CameraIntrinsics(width=info.width, height=info.height, fx=float(info.k[0]), fy=float(info.k[4]),
                                      cx=float(info.k[2]), cy=float(info.k[5]))
        frame = CameraFrame(
            rgb=image_pixels(parts["color"]), depth=image_pixels(parts["depth"]).astype(np.float32),
            segmentation=_segmentation(parts["segmentation"]), labels=dict(meta.labels),
            intrinsics=intrinsics, world_from_camera=np.array(meta.world_from_camera, dtype=np.float64),
            sim_time_s=self._sim_s(parts["color"].header), camera_name=camera_name_of(parts["color"].header.frame_id),
        )
        return FrameRecord(frame=frame, meta=meta)
