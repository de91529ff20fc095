"""Direct little-endian CDR packing of the three messages recorded at 50 Hz and more
(sensor_msgs/JointState, geometry_msgs/PoseStamped, tf2_msgs/TFMessage).

rosbags' generic serializer costs about 30 us a message, which at two arms x three topics + /tf
is most of what recording a trial costs. These packers write the same bytes (tests compare them
with rosbags' ``serialize_cdr`` byte for byte); everything else goes through rosbags.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache
from typing import NamedTuple

import numpy as np

CDR_LE_HEADER = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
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

    def bytes(self) -> bytes:
        return b"".join(self.parts)


# Each message's layout depends only on its strings and array lengths, which stay the same for a
# topic; the layout is computed once and each message only fills in the stamp and the numbers.


@lru_cache(maxsize=512)
def _joint_state_layout(frame_id: str, names: tuple[str, ...], lengths: tuple[int, int, int]):
    buf = _Buffer()
    buf.header(0, frame_id)
    buf.u32(len(names))
    for name in names:
        buf.string(name)
    offsets: list[int | None] = []
    for n in lengths:
        buf.u32(n)
        if n:
            buf.align(8)
            offsets.append(len(CDR_LE_HEADER) + buf.size)
            buf.raw(bytes(8 * n))
        else:
            offsets.append(None)
    return buf.bytes(), tuple(offsets)


def joint_state(log_time_ns: int, frame_id: str, names: tuple[str, ...] | list[str], position: np.ndarray,
                velocity: np.ndarray, effort: np.ndarray) -> bytes:
    arrays = tuple(np.ascontiguousarray(a, dtype="<f8").reshape(-1) for a in (position, velocity, effort))
    template, offsets = _joint_state_layout(frame_id, tuple(names), tuple(a.size for a in arrays))
    out = bytearray(template)
    _STAMP.pack_into(out, len(CDR_LE_HEADER), log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000)
    for offset, values in zip(offsets, arrays):
        if offset is not None:
            out[offset: offset + 8 * values.size] = values.tobytes()
    return bytes(out)


_F8 = np.dtype("<f8")


def _floats(values) -> list[float]:
    """``[float(v) for v in values]``, the same numbers, without a numpy scalar per element."""
    if type(values) is np.ndarray and values.dtype is _F8:
        return values.tolist()
    return np.asarray(values, dtype=np.float64).tolist()


def _f64_bytes(values) -> bytes:
    """The values as little-endian float64, flattened (what joint_state writes for an array)."""
    if type(values) is np.ndarray and values.dtype is _F8:
        return values.tobytes()
    return np.ascontiguousarray(values, dtype="<f8").tobytes()


# A message whose only varying parts are a few fixed-size fields (stamps, numbers) is one Struct: the
# template's fixed pieces as "Ns" fields between the varying ones, packed in one call.


def _filled(template: bytes, holes: Sequence[tuple[int, str]]) -> tuple[struct.Struct, tuple[bytes, ...]]:
    """The Struct that packs ``template`` with its ``holes`` (offset, struct format) filled, and the fixed
    pieces around the holes (len(holes) + 1 of them), in the order the Struct takes them."""
    pieces, formats, at = [], ["<"], 0
    for offset, fmt in holes:
        pieces.append(template[at:offset])
        formats.append(f"{offset - at}s{fmt}")
        at = offset + struct.calcsize("<" + fmt)
    pieces.append(template[at:])
    formats.append(f"{len(template) - at}s")
    packer = struct.Struct("".join(formats))
    assert packer.size == len(template)
    return packer, tuple(pieces)


@lru_cache(maxsize=64)
def _pose_layout(frame_id: str):
    buf = _Buffer()
    buf.header(0, frame_id)
    buf.align(8)
    offset = len(CDR_LE_HEADER) + buf.size
    buf.raw(bytes(8 * 7))
    return _filled(buf.bytes(), [(len(CDR_LE_HEADER), "iI"), (offset, "7d")])


def pose_stamped(log_time_ns: int, frame_id: str, position: np.ndarray, quaternion_xyzw: tuple[float, ...]) -> bytes:
    packer, (p0, p1, p2) = _pose_layout(frame_id)
    sec, nanosec = divmod(log_time_ns, 1_000_000_000)
    return packer.pack(p0, sec, nanosec, p1, *_floats(position), *quaternion_xyzw, p2)


@lru_cache(maxsize=64)
def _tf_layout(parent: str, children: tuple[str, ...]):
    buf = _Buffer()
    buf.u32(len(children))
    holes: list[tuple[int, str]] = []
    for child in children:
        buf.align(4)
        holes.append((len(CDR_LE_HEADER) + buf.size, "iI"))
        buf.header(0, parent)
        buf.string(child)
        buf.align(8)
        holes.append((len(CDR_LE_HEADER) + buf.size, "7d"))
        buf.raw(bytes(8 * 7))
    return _filled(buf.bytes(), holes)


def tf_message(log_time_ns: int, parent: str, transforms: Sequence[tuple[str, np.ndarray, tuple[float, ...]]]) -> bytes:
    """transforms: (child frame, translation (3,), rotation as x, y, z, w)."""
    return _packed_tf(log_time_ns, parent, tuple(child for child, _, _ in transforms),
                      [(translation, rotation_xyzw) for _, translation, rotation_xyzw in transforms])


def tf_poses(log_time_ns: int, parent: str, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> bytes:
    """tf_message of ``{child: (translation (3,), rotation as w, x, y, z)}`` (ObjectPoses.poses), in one pass."""
    return _packed_tf(log_time_ns, parent, tuple(poses),
                      [(translation, _xyzw(rotation_wxyz)) for translation, rotation_wxyz in poses.values()])


def _packed_tf(log_time_ns: int, parent: str, children: tuple[str, ...],
               transforms: list[tuple[np.ndarray, tuple[float, ...]]]) -> bytes:
    """A TFMessage from ``parent`` to each child: (translation (3,), rotation as x, y, z, w) in child order."""
    packer, pieces = _tf_layout(parent, children)
    sec, nanosec = divmod(log_time_ns, 1_000_000_000)
    args: list = [pieces[0]]
    for i, (translation, rotation_xyzw) in enumerate(transforms):
        args += (sec, nanosec, pieces[2 * i + 1], *_floats(translation), *rotation_xyzw, pieces[2 * i + 2])
    return packer.pack(*args)


def _xyzw(wxyz) -> tuple[float, float, float, float]:
    """A w, x, y, z quaternion (the records' order) as x, y, z, w (ROS's), the floats _floats gives."""
    w, x, y, z = _floats(wxyz)
    return x, y, z, w


@lru_cache(maxsize=64)
def _arm_layout(frame_id: str, world: str, names: tuple[str, ...], positions: int, velocities: int):
    """The three messages of an arm's state: its JointState, tip PoseStamped and jaw JointState."""
    template, (position_at, velocity_at, _) = _joint_state_layout(frame_id, names, (positions, velocities, 0))
    holes = [(len(CDR_LE_HEADER), "iI")]
    holes += [(position_at, f"{8 * positions}s")] if position_at is not None else []
    holes += [(velocity_at, f"{8 * velocities}s")] if velocity_at is not None else []
    jaw_template, (jaw_position_at, jaw_velocity_at, _) = _joint_state_layout(frame_id, ("jaw",), (1, 1, 0))
    jaw = _filled(jaw_template, [(len(CDR_LE_HEADER), "iI"), (jaw_position_at, "d"), (jaw_velocity_at, "d")])
    return _filled(template, holes), _pose_layout(world), jaw


def arm_state(log_time_ns: int, frame_id: str, world: str, names: tuple[str, ...], positions: np.ndarray,
              velocities: np.ndarray, tip_position: np.ndarray, tip_quaternion_wxyz: np.ndarray, jaw_angle: float,
              jaw_velocity: float) -> tuple[bytes, bytes, bytes]:
    """An ArmState's measured_js, measured_cp (in ``world``) and jaw/measured_js, each what joint_state
    and pose_stamped write (no effort), in one pass."""
    position_bytes, velocity_bytes = _f64_bytes(positions), _f64_bytes(velocities)
    (js, js_pieces), (cp, cp_pieces), (jaw, jaw_pieces) = _arm_layout(
        frame_id, world, names, len(position_bytes) // 8, len(velocity_bytes) // 8)
    sec, nanosec = divmod(log_time_ns, 1_000_000_000)
    arrays = [data for data in (position_bytes, velocity_bytes) if data]
    js_args = [js_pieces[0], sec, nanosec]
    for piece, data in zip(js_pieces[1:], arrays):
        js_args += (piece, data)
    js_args.append(js_pieces[-1])
    return (js.pack(*js_args),
            cp.pack(cp_pieces[0], sec, nanosec, cp_pieces[1], *_floats(tip_position), *_xyzw(tip_quaternion_wxyz),
                    cp_pieces[2]),
            jaw.pack(jaw_pieces[0], sec, nanosec, jaw_pieces[1], jaw_angle, jaw_pieces[2], jaw_velocity, jaw_pieces[3]))


@lru_cache(maxsize=64)
def _image_layout(frame_id: str, height: int, width: int, encoding: str, step: int, size: int):
    buf = _Buffer()
    buf.header(0, frame_id)
    buf.u32(height)
    buf.u32(width)
    buf.string(encoding)
    buf.raw(b"\0")  # is_bigendian
    buf.u32(step)
    buf.u32(size)
    return _filled(buf.bytes(), [(len(CDR_LE_HEADER), "iI")])


def image(log_time_ns: int, frame_id: str, pixels: np.ndarray, encoding: str) -> bytes:
    """sensor_msgs/Image of a little-endian (H, W[, C]) array; one copy of the pixels."""
    height, width = pixels.shape[:2]
    data = np.ascontiguousarray(pixels).data.cast("B")
    packer, (p0, p1) = _image_layout(frame_id, height, width, encoding, data.nbytes // height, data.nbytes)
    sec, nanosec = divmod(log_time_ns, 1_000_000_000)
    return b"".join((packer.pack(p0, sec, nanosec, p1), data))


# ---------------------------------------------------------------- reading
# The same three messages read back (replay reads every one of them): a direct little-endian CDR reader
# that gives what rosbags' deserialize_cdr gives for the fields the record assembler reads, as
# namedtuples of the same field names. Anything else (big-endian data, other types) goes to rosbags.

class Time(NamedTuple):
    sec: int
    nanosec: int


class Header(NamedTuple):
    stamp: Time
    frame_id: str


class JointState(NamedTuple):
    header: Header
    name: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class Vector3(NamedTuple):
    x: float
    y: float
    z: float


class Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


class Pose(NamedTuple):
    position: Vector3
    orientation: Quaternion


class PoseStamped(NamedTuple):
    header: Header
    pose: Pose


class Transform(NamedTuple):
    translation: Vector3
    rotation: Quaternion


class TransformStamped(NamedTuple):
    header: Header
    child_frame_id: str
    transform: Transform


class TFMessage(NamedTuple):
    transforms: list[TransformStamped]


_I32U32 = struct.Struct("<iI")
_U32_AT = _U32.unpack_from
_BODY = len(CDR_LE_HEADER)


def _read_string(data: bytes, at: int) -> tuple[str, int]:
    at += -(at - _BODY) % 4
    (size,) = _U32_AT(data, at)
    at += 4
    if size == 0 or data[at + size - 1] != 0:
        raise ValueError("malformed CDR string")
    return data[at: at + size - 1].decode(), at + size


def _read_header(data: bytes, at: int) -> tuple[Header, int]:
    at += -(at - _BODY) % 4
    sec, nanosec = _I32U32.unpack_from(data, at)
    frame_id, at = _read_string(data, at + 8)
    return Header(Time(sec, nanosec), frame_id), at


def _read_doubles(data: bytes, at: int) -> tuple[np.ndarray, int]:
    at += -(at - _BODY) % 4
    (count,) = _U32_AT(data, at)
    at += 4
    if count:
        at += -(at - _BODY) % 8
    end = at + 8 * count
    if end > len(data):
        raise ValueError("CDR array runs past the message")
    return np.frombuffer(data, dtype="<f8", count=count, offset=at).astype(np.float64), end


def read_joint_state(data: bytes) -> JointState:
    header, at = _read_header(data, _BODY)
    at += -(at - _BODY) % 4
    (count,) = _U32_AT(data, at)
    at += 4
    names = []
    for _ in range(count):
        name, at = _read_string(data, at)
        names.append(name)
    position, at = _read_doubles(data, at)
    velocity, at = _read_doubles(data, at)
    effort, at = _read_doubles(data, at)
    return JointState(header, names, position, velocity, effort)


def _read_pose(data: bytes, at: int) -> tuple[tuple[float, ...], int]:
    at += -(at - _BODY) % 8
    return _F64x7.unpack_from(data, at), at + 56


def read_pose_stamped(data: bytes) -> PoseStamped:
    header, at = _read_header(data, _BODY)
    (px, py, pz, qx, qy, qz, qw), _ = _read_pose(data, at)
    return PoseStamped(header, Pose(Vector3(px, py, pz), Quaternion(qx, qy, qz, qw)))


def read_tf_message(data: bytes) -> TFMessage:
    (count,) = _U32_AT(data, _BODY)
    at = _BODY + 4
    transforms = []
    for _ in range(count):
        header, at = _read_header(data, at)
        child, at = _read_string(data, at)
        (tx, ty, tz, qx, qy, qz, qw), at = _read_pose(data, at)
        transforms.append(TransformStamped(header, child, Transform(Vector3(tx, ty, tz), Quaternion(qx, qy, qz, qw))))
    return TFMessage(transforms)


READERS = {"sensor_msgs/msg/JointState": read_joint_state, "geometry_msgs/msg/PoseStamped": read_pose_stamped,
           "tf2_msgs/msg/TFMessage": read_tf_message}


def read(data: bytes, msgtype: str):
    """The message if it is one of READERS' types in little-endian CDR, else None (use rosbags)."""
    reader = READERS.get(msgtype)
    if reader is None or bytes(data[:4]) != CDR_LE_HEADER:
        return None
    try:
        return reader(bytes(data))
    except (struct.error, ValueError, UnicodeDecodeError):
        return None
