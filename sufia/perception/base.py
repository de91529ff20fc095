"""The perception contract: a module turns a camera frame and an object name into detections."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sufia.errors import UnknownName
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


class PerceptionModule(ABC):
    name: ClassVar[str]
    uses_ground_truth_masks: ClassVar[bool]

    @abstractmethod
    def detect(self, frame: CameraFrame, object_name: str) -> list[Detection]:
        """Every instance of ``object_name`` visible in the frame; [] when none is."""


_REGISTRY: dict[str, type[PerceptionModule]] = {}


def register_perception(cls: type[PerceptionModule]) -> type[PerceptionModule]:
    _REGISTRY[cls.name] = cls
    return cls


def perception_names() -> list[str]:
    from sufia.perception import sim_segmentation, color  # noqa: F401

    return sorted(_REGISTRY)


def get_perception(name: str) -> PerceptionModule:
    names = perception_names()
    if name not in _REGISTRY:
        raise UnknownName("perception module", name, names)
    return _REGISTRY[name]()
