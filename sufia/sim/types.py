"""Plain data passed between the simulator, perception, the API library and the recorder.

Conventions: metres, radians, seconds; world frame z up with the table surface at z = 0;
quaternions are (w, x, y, z) as in MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Pose:
    position: np.ndarray  # (3,) metres, world frame
    quaternion: np.ndarray  # (4,) w, x, y, z

    def as_dict(self) -> dict:
        return {"position": [float(v) for v in self.position], "quaternion": [float(v) for v in self.quaternion]}


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraFrame:
    """One RGB-D observation with instance segmentation.

    ``segmentation`` holds an object *instance* id per pixel (-1 for background); ``labels``
    maps each instance id to its semantic class ("needle", "vessel", "shunt", "tube",
    "tissue_pad", "PSM1", ...). Two needles are two instance ids with the label "needle".
    ``world_from_camera`` is a 4x4 transform in the OpenCV camera convention
    (x right, y down, z forward), so back-projection is the textbook pinhole model.
    """

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metric z-depth in metres
    segmentation: np.ndarray  # (H, W) int32 instance ids, -1 background
    labels: dict[int, str]
    intrinsics: CameraIntrinsics
    world_from_camera: np.ndarray  # (4, 4)
    sim_time_s: float
    camera_name: str = "endoscope"


@dataclass(frozen=True)
class CheckResult:
    """What a task's success checker found; ``metrics`` are the measured values behind it."""

    success: bool
    reason: str
    metrics: dict[str, float] = field(default_factory=dict)
