"""Direct little-endian CDR packing of the three messages recorded at 50 Hz and more
(sensor_msgs/JointState, geometry_msgs/PoseStamped, tf2_msgs/TFMessage).

rosbags' generic serializer costs about 30 us a message, which at two arms x three topics + /tf
is most of what recording a trial costs. These packers write the same bytes (tests compare them
with rosbags' ``serialize_cdr`` byte for byte); everything else goes through rosbags.
"""

from __future__ import annotations

import struct

import numpy as np

CDR_LE_HEADER = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64x3 = struct.Struct("<3d")
_F64x4 = struct.Struct("<4d")
_F64x7 = struct.Struct("<7d")


class _Buffer:
    """Body after the encapsulation header; alignment is relative to the body start."""

    __slots__ = ("parts", "size")

    def __init__(self) -> None:
        self.parts: list[bytes] = [CDR_LE_HEADER]
        self.size = 0

    def align(self, n: int) -> None:
        pad = -self.size % n
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad

    def raw(self, data: bytes) -> None:
        self.parts.append(data)
        self.size += len(data)

    def u32(self, value: int) -> None:
        self.align(4)
        self.raw(_U32.pack(value))

    def string(self, text: str) -> None:
        data = text.encode() + b"\0"
        self.u32(len(data))
        self.raw(data)

    def header(self, log_time_ns: int, frame_id: str) -> None:
        self.align(4)
        self.raw(_STAMP.pack(log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000))
        self.string(frame_id)

    def f64_sequence(self, values: np.ndarray) -> None:
        values = np.ascontiguousarray(values, dtype="<f8")
        self.u32(values.size)
        if values.size:
            self.align(8)
            self.raw(values.tobytes())

    def doubles(self, packer: struct.Struct, *values: float) -> None:
        self.align(8)
        self.raw(packer.pack(*values))

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def joint_state(log_time_ns: int, frame_id: str, names: tuple[str, ...] | list[str], position: np.ndarray,
                velocity: np.ndarray, effort: np.ndarray) -> bytes:
    buf = _Buffer()
    buf.header(log_time_ns, frame_id)
    buf.u32(len(names))
    for name in names:
        buf.string(name)
    buf.f64_sequence(position)
    buf.f64_sequence(velocity)
    buf.f64_sequence(effort)
    return buf.bytes()


def pose_stamped(log_time_ns: int, frame_id: str, position: np.ndarray, quaternion_xyzw: tuple[float, ...]) -> bytes:
    buf = _Buffer()
    buf.header(log_time_ns, frame_id)
    buf.doubles(_F64x7, *(float(v) for v in position), *quaternion_xyzw)
    return buf.bytes()


def tf_message(log_time_ns: int, parent: str, transforms: list[tuple[str, np.ndarray, tuple[float, ...]]]) -> bytes:
    """transforms: (child frame, translation (3,), rotation as x, y, z, w)."""
    buf = _Buffer()
    buf.u32(len(transforms))
    for child, translation, rotation_xyzw in transforms:
        buf.header(log_time_ns, parent)
        buf.string(child)
        buf.doubles(_F64x7, *(float(v) for v in translation), *rotation_xyzw)
    return buf.bytes()
