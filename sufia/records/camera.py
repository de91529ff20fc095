"""Camera records: an RGB-D frame with instance segmentation, the metadata recorded beside it,
and the pair of the two that a perception query or the periodic stream emits.

Frames stay frozen dataclasses of numpy arrays, not pydantic models: they are built on the
render path and written as ROS 2 Images (CDR), never as JSON, so validation would only cost time.
Each field's description is in its ``metadata`` (``dataclasses.fields(CameraFrame)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from .base import JsonRecord
from .names import Kind


def _doc(description: str) -> dict[str, str]:
    """A dataclass field's description, as the metadata ``dataclasses.fields`` shows."""
    return {"description": description}


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a frame (pixels)."""

    width: int = field(metadata=_doc("Image width, pixels."))
    height: int = field(metadata=_doc("Image height, pixels."))
    fx: float = field(metadata=_doc("Focal length along x, pixels."))
    fy: float = field(metadata=_doc("Focal length along y, pixels."))
    cx: float = field(metadata=_doc("Principal point x, pixels."))
    cy: float = field(metadata=_doc("Principal point y, pixels."))

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


# A MuJoCo camera looks along -z with y up; CameraFrame.world_from_camera looks along +z with y down.
MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


def opencv_camera_pose(cam_xmat: np.ndarray, cam_xpos: np.ndarray) -> np.ndarray:
    """4x4 world_from_camera in the OpenCV convention from a MuJoCo camera's xmat (9 or 3x3) and xpos."""
    transform = np.eye(4)
    transform[:3, :3] = np.asarray(cam_xmat).reshape(3, 3) @ MUJOCO_TO_OPENCV
    transform[:3, 3] = cam_xpos
    return transform


@dataclass(frozen=True)
class CameraFrame:
    """One RGB-D observation with instance segmentation.

    ``segmentation`` holds an object *instance* id per pixel (-1 for background); ``labels``
    maps each instance id to its semantic class ("needle", "vessel", "shunt", "tube",
    "tissue_pad", "PSM1", ...). Two needles are two instance ids with the label "needle".
    ``world_from_camera`` is a 4x4 transform in the OpenCV camera convention
    (x right, y down, z forward), so back-projection is the textbook pinhole model.
    """

    rgb: np.ndarray = field(metadata=_doc("(H, W, 3) uint8 colour image."))
    depth: np.ndarray = field(metadata=_doc("(H, W) float32 metric z-depth, metres."))
    segmentation: np.ndarray = field(metadata=_doc("(H, W) int32 instance ids, -1 background."))
    labels: dict[int, str] = field(metadata=_doc("Instance id -> semantic class."))
    intrinsics: CameraIntrinsics = field(metadata=_doc("Pinhole intrinsics."))
    world_from_camera: np.ndarray = field(metadata=_doc("(4, 4) camera pose in the world, OpenCV optical convention."))
    sim_time_s: float = field(metadata=_doc("Simulated time of the render, seconds."))
    camera_name: str = field(default="endoscope", metadata=_doc("Camera name (the optical frame id of the images)."))


class CameraMeta(JsonRecord):
    """Describes the camera frame recorded at the same sim time (labels are not in sensor_msgs)."""

    kind: Literal["camera_meta"] = Field("camera_meta", description="Record kind tag.")
    frame_index: int = Field(description="Index of the frame over the trial, from 0.")
    reason: Literal["perception", "periodic", "scene_context"] = Field(
        description="Why the frame was taken (scene_context: the image sent to the scene-context model).")
    query: str | None = Field(None, description="For perception frames: the object asked for.")
    call_id: int | None = Field(
        None, description="For perception frames: the ApiCall that took it (None in files of format 1).")
    labels: dict[int, str] = Field(description="Instance id -> semantic class, for the segmentation image.")
    world_from_camera: list[list[float]] = Field(description="4x4 camera pose in the world, OpenCV optical convention.")


@dataclass(frozen=True)
class FrameRecord:
    """A camera frame and why it was taken (written as four ROS messages and a CameraMeta)."""

    kind: ClassVar[str] = Kind.CAMERA_FRAME
    frame: CameraFrame = field(metadata=_doc("The images, intrinsics and pose."))
    meta: CameraMeta = field(metadata=_doc("Why it was taken, the call that took it, and the labels."))
