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
