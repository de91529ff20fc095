"""The direct CDR packers write exactly the bytes rosbags' serializer writes."""

from __future__ import annotations

import numpy as np
import pytest

from sufia.store import cdr_pack
from sufia.store.codecs import TYPESTORE

T = TYPESTORE.types


def header(t, frame):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id=frame)


def quaternion(q):
    return T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])


@pytest.mark.parametrize("joints", [0, 1, 2, 6, 7])
@pytest.mark.parametrize("frame", ["", "PSM1", "ECM_long_frame"])
def test_joint_state_bytes_equal_rosbags(joints, frame):
    rng = np.random.default_rng(joints)
    names = [("psm_joint_" + "x" * i) for i in range(joints)]
    t = int(rng.integers(0, 2**40))
    for effort in (np.zeros(0), rng.standard_normal(joints)):
        q, v = rng.standard_normal(joints), rng.standard_normal(joints)
        reference = TYPESTORE.serialize_cdr(
            T["sensor_msgs/msg/JointState"](header=header(t, frame), name=names, position=q, velocity=v, effort=effort),
            "sensor_msgs/msg/JointState")
        assert cdr_pack.joint_state(t, frame, names, q, v, effort) == bytes(reference)


@pytest.mark.parametrize("frame", ["", "w", "world", "base_link_x"])
def test_pose_stamped_bytes_equal_rosbags(frame):
    rng = np.random.default_rng(len(frame))
    p, q, t = rng.standard_normal(3), rng.standard_normal(4), int(rng.integers(0, 2**40))
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]), orientation=quaternion(q))
    reference = TYPESTORE.serialize_cdr(T["geometry_msgs/msg/PoseStamped"](header=header(t, frame), pose=pose),
                                        "geometry_msgs/msg/PoseStamped")
    assert cdr_pack.pose_stamped(t, frame, p, tuple(q)) == bytes(reference)


@pytest.mark.parametrize("count", [0, 1, 3])
def test_tf_message_bytes_equal_rosbags(count):
    rng = np.random.default_rng(count)
    t = int(rng.integers(0, 2**40))
    items = [(f"object_{'y' * i}", rng.standard_normal(3), tuple(rng.standard_normal(4))) for i in range(count)]
    transforms = [
        T["geometry_msgs/msg/TransformStamped"](
            header=header(t, "world"), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]), rotation=quaternion(q)))
        for child, p, q in items
    ]
    reference = TYPESTORE.serialize_cdr(T["tf2_msgs/msg/TFMessage"](transforms=transforms), "tf2_msgs/msg/TFMessage")
    assert cdr_pack.tf_message(t, "world", items) == bytes(reference)


@pytest.mark.parametrize("encoding,dtype,channels", [("rgb8", np.uint8, 3), ("32FC1", "<f4", 1), ("32SC1", "<i4", 1),
                                                     ("mono8", np.uint8, 1)])
@pytest.mark.parametrize("frame", ["", "endoscope", "cam"])
def test_image_bytes_equal_rosbags(encoding, dtype, channels, frame):
    rng = np.random.default_rng(7)
    shape = (5, 7, channels) if channels > 1 else (5, 7)
    pixels = (rng.standard_normal(shape) * 100).astype(dtype)
    t = int(rng.integers(0, 2**40))
    raw = pixels.view(np.uint8).reshape(-1)
    reference = TYPESTORE.serialize_cdr(
        T["sensor_msgs/msg/Image"](header=header(t, frame), height=5, width=7, encoding=encoding, is_bigendian=0,
                                   step=raw.size // 5, data=raw), "sensor_msgs/msg/Image")
    assert cdr_pack.image(t, frame, pixels, encoding) == bytes(reference)


def _same_fields(ours, theirs) -> None:
    """Every field of our namedtuple equals rosbags' attribute of the same name, recursively, bit for bit."""
    for name in ours._fields:
        mine, reference = getattr(ours, name), getattr(theirs, name)
        if hasattr(mine, "_fields"):
            _same_fields(mine, reference)
        elif isinstance(mine, np.ndarray):
            assert mine.dtype == np.float64 and mine.tobytes() == np.asarray(reference, np.float64).tobytes(), name
        elif isinstance(mine, list) and mine and hasattr(mine[0], "_fields"):
            assert len(mine) == len(reference)
            for a, b in zip(mine, reference):
                _same_fields(a, b)
        elif isinstance(mine, float):
            assert np.float64(mine).tobytes() == np.float64(reference).tobytes(), name
        else:
            assert mine == reference and type(mine) is type(reference), name


@pytest.mark.parametrize("size", [0, 1, 2, 5, 7])
@pytest.mark.parametrize("frame", ["", "w", "PSM1", "ECM_long_frame"])
def test_state_messages_read_back_as_rosbags_reads_them(size, frame):
    rng = np.random.default_rng(size * 10 + len(frame))
    t = int(rng.integers(0, 2**40))
    names = [("j" + "x" * i) for i in range(size)]
    js = cdr_pack.joint_state(t, frame, names, rng.standard_normal(size), rng.standard_normal(size),
                              rng.standard_normal(size) if size % 2 else np.zeros(0))
    cp = cdr_pack.pose_stamped(t, frame, rng.standard_normal(3), tuple(rng.standard_normal(4)))
    tf = cdr_pack.tf_message(t, frame, [("o" * (i + 1), rng.standard_normal(3), tuple(rng.standard_normal(4)))
                                        for i in range(size)])
    for data, msgtype in ((js, "sensor_msgs/msg/JointState"), (cp, "geometry_msgs/msg/PoseStamped"),
                          (tf, "tf2_msgs/msg/TFMessage")):
        ours = cdr_pack.read(data, msgtype)
        assert ours is not None
        _same_fields(ours, TYPESTORE.deserialize_cdr(data, msgtype))
        assert cdr_pack.read(data[:-1], msgtype) is None  # cut short: left to rosbags, which says why
        assert cdr_pack.read(b"\x00\x00" + data[2:], msgtype) is None  # big-endian: left to rosbags
    assert cdr_pack.read(js, "sensor_msgs/msg/Image") is None


@pytest.mark.parametrize("joints", [0, 1, 6])
def test_arm_state_writes_what_joint_state_and_pose_stamped_write(joints):
    rng = np.random.default_rng(joints + 20)
    names = tuple(f"PSM1_joint_{'z' * i}" for i in range(joints))
    t = int(rng.integers(0, 2**40))
    cases = [  # float64 arrays (the recorder's), then other types the slower path converts
        (rng.standard_normal(joints), rng.standard_normal(joints), rng.standard_normal(3), rng.standard_normal(4),
         float(rng.standard_normal()), float(rng.standard_normal())),
        (rng.standard_normal(joints).astype(np.float32), list(rng.standard_normal(joints)), [1, 2, 3], (1, 0, 0, 0),
         np.float32(0.25), 1),
        (rng.standard_normal(joints), rng.standard_normal(joints + 1), np.array([0.1, np.nan, -np.inf]),
         np.array([0.5, -0.5, 0.5, -0.5]), np.float64(-0.0), np.nan),
    ]
    for q, v, p, quat, jaw, jaw_velocity in cases:
        w, x, y, z = np.asarray(quat, np.float64).tolist()
        expected = (cdr_pack.joint_state(t, "PSM1", names, q, v, np.zeros(0)),
                    cdr_pack.pose_stamped(t, "world", p, (x, y, z, w)),
                    cdr_pack.joint_state(t, "PSM1", ("jaw",), np.array([jaw]), np.array([jaw_velocity]), np.zeros(0)))
        assert cdr_pack.arm_state(t, "PSM1", "world", names, q, v, p, quat, jaw, jaw_velocity) == expected


@pytest.mark.parametrize("count", [0, 1, 3])
def test_tf_poses_writes_what_tf_message_writes(count):
    rng = np.random.default_rng(count + 30)
    t = int(rng.integers(0, 2**40))
    poses = {f"object_{'q' * i}": (rng.standard_normal(3), rng.standard_normal(4)) for i in range(count)}
    items = [(name, p, (q[1], q[2], q[3], q[0])) for name, (p, q) in poses.items()]
    assert cdr_pack.tf_poses(t, "world", poses) == cdr_pack.tf_message(t, "world", items)
