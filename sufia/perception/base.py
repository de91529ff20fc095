"""The perception contract: a module turns a camera frame and an object name into detections.

Modules are plugins in the ``sufia.perception`` entry-point group (sufia's own are declared in
pyproject.toml), discovered and loaded like every plugin kind (:mod:`sufia.plugins`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sufia.plugins import PluginRegistry, subclass_check
from sufia.records import CameraFrame


@dataclass(frozen=True)
class GraspCandidate:
    position: np.ndarray  # (3,) world, metres
    yaw: float  # rotation of the jaw about world z that closes the jaws across the object, radians


@dataclass(frozen=True)
class CircleFit:
    centre: np.ndarray  # (3,)
    radius: float
    normal: np.ndarray  # (3,) unit normal of the needle plane
    inlier_ratio: float


@dataclass(frozen=True)
class Detection:
    """One object instance found in a frame, in world coordinates."""

    name: str
    position: np.ndarray  # (3,) centre of the oriented bounding box
    orientation: np.ndarray  # (3, 3) rotation matrix, columns = box axes (longest first)
    dimensions: np.ndarray  # (3,) extents along the box axes, metres
    pixel_count: int
    circle: CircleFit | None = None
    grasp_candidates: tuple[GraspCandidate, ...] = field(default_factory=tuple)
    # Something nearer the camera (an instrument) borders the object's pixels: part of it may be
    # hidden, so the box (of the visible part) can be off by up to the hidden length; the
    # circle of a needle is the steadier estimate then.
    partly_occluded: bool = False
    # The measured surface points (N, 3), world frame: not printed; verify_object registers a
    # partly hidden object's visible points against an earlier full view (perception/tracking.py).
    points: np.ndarray | None = field(default=None, repr=False, compare=False)


class PerceptionModule(ABC):
    name: ClassVar[str]
    uses_ground_truth_masks: ClassVar[bool]

    @abstractmethod
    def detect(self, frame: CameraFrame, object_name: str) -> list[Detection]:
        """Every instance of ``object_name`` visible in the frame; [] when none is."""


PERCEPTION: PluginRegistry[type[PerceptionModule]] = PluginRegistry(
    "perception module", "sufia.perception", subclass_check("perception module", PerceptionModule)
)


def perception_names() -> list[str]:
    return PERCEPTION.names()


def get_perception(name: str) -> PerceptionModule:
    """The module registered as ``name``, or for ``onnx:PATH`` the ONNX model at PATH."""
    if name.startswith("onnx:"):
        from sufia.perception.onnx_model import OnnxPerception, onnx_path

        path = onnx_path(name)
        assert path is not None
        return OnnxPerception(path)
    return PERCEPTION.load(name)()


def perception_provenance(module: PerceptionModule) -> dict[str, str]:
    """What the trial header's versions record about a module's weights (a learned module's
    model file and its sha256), so a replay names exactly which weights ran; {} for others."""
    provenance = getattr(module, "provenance", None)
    return dict(provenance()) if callable(provenance) else {}
