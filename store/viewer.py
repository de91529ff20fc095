"""ViewerChannels: the viewer-only messages (store/ros_channels.py) the recorder writes beside each record.

A pure function of the records seen so far, so files stay deterministic.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

import numpy as np

from sufia.records import ArmState, FrameRecord, ObjectPoses, opencv_camera_pose
from sufia.store.codecs import TYPESTORE, ChannelSpec, ros_channel
from sufia.store.markers import MARKER_ARRAY, MARKERS_TOPIC, SceneMarkers
from sufia.store.ros_channels import (
    LOG,
    ROSOUT_TOPIC,
    TF_MESSAGE,
    TF_STATIC_TOPIC,
    VIEWER_PREFIX,
    camera_transforms,
    log_line,
    stamp,
)

log = logging.getLogger(__name__)
_NO_MESSAGES: list[tuple[ChannelSpec, bytes]] = []


def _log_message(log_time_ns: int, level: int, name: str, text: str) -> bytes:
    sec, nanosec = stamp(log_time_ns)
    message = TYPESTORE.types[LOG](
        stamp=TYPESTORE.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
        level=level, name=name, msg=text, file="", function="", line=0)
    return bytes(TYPESTORE.serialize_cdr(message, LOG))


def tf_static_message(log_time_ns: int, transforms: list[tuple[str, str, np.ndarray, tuple]]) -> bytes:
    """TFMessage with a parent per transform (cdr_pack.tf_message has one parent for all; this one is rare)."""
    T = TYPESTORE.types
    sec, nanosec = stamp(log_time_ns)
    message = T[TF_MESSAGE](transforms=[
        T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](*(float(v) for v in translation)),
                rotation=T["geometry_msgs/msg/Quaternion"](*quat)))
        for parent, child, translation, quat in transforms])
    return bytes(TYPESTORE.serialize_cdr(message, TF_MESSAGE))


def load_scene(attachments: dict[str, bytes]):
    """The trial's model: its exact binary (scene.mjb) when attached, else scene.xml compiled; None when
    there is no scene or MuJoCo cannot load it (the file is then written without /tf_static and markers)."""
    import mujoco

    try:
        if attachments.get("scene.mjb"):
            return mujoco.MjModel.from_binary_path("scene.mjb", {"scene.mjb": bytes(attachments["scene.mjb"])})
        if attachments.get("scene.xml"):
            return mujoco.MjModel.from_xml_string(bytes(attachments["scene.xml"]).decode())
    except Exception:  # noqa: BLE001 - mujoco raises ValueError, and decode UnicodeDecodeError
        return None
    return None


def scene_camera_pose(model, camera: str = "endoscope") -> np.ndarray | None:
    """world_from_camera (OpenCV) of the scene's camera at the model's reference state, or None."""
    import mujoco

    camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    if camera_id < 0:
        return None
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    return opencv_camera_pose(data.cam_xmat[camera_id], data.cam_xpos[camera_id])


class ViewerChannels:
    def __init__(self) -> None:
        self._camera_pose: tuple[str, np.ndarray] | None = None
        self._markers: SceneMarkers | None = None

    def start(self, attachments: dict[str, bytes], log_time_ns: int) -> Iterator[tuple[ChannelSpec, bytes]]:
        """Messages written right after the header: /tf_static of the scene's endoscope (and the scene
        compiled once for the markers)."""
        model = load_scene(attachments)
        if model is None:
            return
        try:
            self._markers = SceneMarkers.from_scene(model, attachments)
        except Exception:  # noqa: BLE001 - a viewer-only channel never stops a recording
            log.exception("no /scene/markers for this trial: its scene could not be drawn")
        pose = scene_camera_pose(model)
        if pose is not None:
            yield from self._camera_tf("endoscope", pose, log_time_ns)

    def messages(self, record: Any, log_time_ns: int) -> Iterator[tuple[ChannelSpec, bytes]]:
        """Viewer messages for one record, written right after the record's own messages."""
        if isinstance(record, ArmState):
            if self._markers is not None:
                self._markers.arm_state(record.arm, record.tip_position, record.tip_quaternion, record.jaw_angle)
            return
        if isinstance(record, ObjectPoses):
            if self._markers is not None:
                yield (ros_channel(MARKERS_TOPIC, MARKER_ARRAY, VIEWER_PREFIX + "markers"),
                       self._markers.message(log_time_ns, record.poses))
            return
        if isinstance(record, FrameRecord):
            yield from self._tf_static(record, log_time_ns)
            return
        line = log_line(record)
        if line is not None:
            level, name, text = line
            yield ros_channel(ROSOUT_TOPIC, LOG, VIEWER_PREFIX + "rosout"), _log_message(log_time_ns, level, name, text)

    def held_messages(self, held: list[tuple[Any, int]]) -> list[list[tuple[ChannelSpec, bytes]]]:
        """``list(messages(record, log_time_ns))`` of each (record, log_time_ns) in order, the MarkerArrays of the
        ObjectPoses among them made at once (SceneMarkers.messages). Where that fails, each record's messages one
        by one, a record that fails then without them (logged), as the recorder does for messages()."""
        out: list[list[tuple[ChannelSpec, bytes]]] = [_NO_MESSAGES] * len(held)  # replaced, never appended to
        markers = self._markers
        saved = (dict(markers._tips) if markers is not None else {}, self._camera_pose)
        try:
            items, at = [], []
            for i, (record, log_time_ns) in enumerate(held):
                kind = type(record)
                if kind is ArmState:
                    if markers is not None:
                        markers.arm_state(record.arm, record.tip_position, record.tip_quaternion, record.jaw_angle)
                elif kind is ObjectPoses:
                    if markers is not None:
                        items.append((log_time_ns, record.poses, dict(markers._tips)))
                        at.append(i)
                else:
                    out[i] = list(self.messages(record, log_time_ns))
            if markers is not None and items:
                spec = ros_channel(MARKERS_TOPIC, MARKER_ARRAY, VIEWER_PREFIX + "markers")
                for i, data in zip(at, markers.messages(items)):
                    out[i] = [(spec, data)]
            return out
        except Exception:  # noqa: BLE001 - redone record by record, so that only a failing record loses its messages
            if markers is not None:
                markers._tips = saved[0]
            self._camera_pose = saved[1]
        for i, (record, log_time_ns) in enumerate(held):
            try:
                out[i] = list(self.messages(record, log_time_ns))
            except Exception:  # noqa: BLE001 - a viewer-only channel never stops a recording
                log.exception("no viewer messages for %s", type(record).__name__)
                out[i] = []
        return out

    def _tf_static(self, record: FrameRecord, log_time_ns: int) -> Iterator[tuple[ChannelSpec, bytes]]:
        yield from self._camera_tf(record.frame.camera_name, np.asarray(record.meta.world_from_camera), log_time_ns)

    def _camera_tf(self, camera: str, pose: np.ndarray, log_time_ns: int) -> Iterator[tuple[ChannelSpec, bytes]]:
        pose = np.asarray(pose, dtype=np.float64)
        if self._camera_pose is not None and self._camera_pose[0] == camera and np.allclose(
                self._camera_pose[1], pose, rtol=0.0, atol=1e-9):
            return  # the same pose (to well below a viewer's precision) is not repeated
        self._camera_pose = (camera, pose)
        transforms = camera_transforms(camera, pose)
        yield ros_channel(TF_STATIC_TOPIC, TF_MESSAGE, VIEWER_PREFIX + "tf_static"), tf_static_message(log_time_ns, transforms)
