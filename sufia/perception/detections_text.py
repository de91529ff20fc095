"""The text detect_object and verify_object print, and its parser.

The LLM only ever sees this text (detect_object returns None, as in the paper). The reference
planner reads the same text back with :func:`parse_detections`, so it has no access to simulator
state beyond what an LLM would see.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from sufia.perception.base import Detection


def _vec(values, digits: int = 4) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}f}" for v in values) + "]"


def rotation_to_rpy(matrix: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (x-y-z extrinsic) of a rotation matrix, radians."""
    from scipy.spatial.transform import Rotation

    roll, pitch, yaw = (float(v) for v in Rotation.from_matrix(matrix).as_euler("xyz"))
    return roll, pitch, yaw


def format_detections(name: str, detections: list[Detection]) -> str:
    if not detections:
        return f"detect_object('{name}'): no instance of '{name}' found in the camera image."
    count = len(detections)
    lines = [f"detect_object('{name}'): {count} instance{'s' if count > 1 else ''} found."]
    for index, det in enumerate(detections):
        lines.append(
            f"{name} {index}: position {_vec(det.position)} m, orientation rpy "
            f"{_vec(rotation_to_rpy(det.orientation), 3)} rad, dimensions {_vec(det.dimensions)} m"
        )
        if det.circle is not None:
            lines.append(f"  circle: centre {_vec(det.circle.centre)} m, radius {det.circle.radius:.4f} m")
        for g_index, grasp in enumerate(det.grasp_candidates):
            lines.append(f"  grasp point {g_index}: position {_vec(grasp.position)} m, gripper yaw {grasp.yaw:.4f} rad")
    return "\n".join(lines)


@dataclass(frozen=True)
class ParsedGrasp:
    position: np.ndarray
    yaw: float


@dataclass(frozen=True)
class ParsedDetection:
    name: str
    index: int
    position: np.ndarray
    rpy: np.ndarray
    dimensions: np.ndarray
    circle_centre: np.ndarray | None
    circle_radius: float | None
    grasps: tuple[ParsedGrasp, ...]


_NUM = r"-?\d+(?:\.\d+)?(?:e-?\d+)?"
_VEC = rf"\[({_NUM}(?:, {_NUM})*)\]"
_HEAD = re.compile(rf"^(\w+) (\d+): position {_VEC} m, orientation rpy {_VEC} rad, dimensions {_VEC} m$")
_CIRCLE = re.compile(rf"^  circle: centre {_VEC} m, radius ({_NUM}) m$")
_GRASP = re.compile(rf"^  grasp point \d+: position {_VEC} m, gripper yaw ({_NUM}) rad$")


def _parse_vec(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split(", ")])


def parse_detections(text: str, name: str) -> list[ParsedDetection]:
    """Every detection of ``name`` printed in ``text`` (the most recent detect_object output wins)."""
    blocks = text.split(f"detect_object('{name}'):")
    if len(blocks) < 2:
        return []
    last = blocks[-1]
    found: list[dict] = []
    for line in last.splitlines():
        if head := _HEAD.match(line):
            if head.group(1) != name:
                break
            found.append(
                {
                    "name": name,
                    "index": int(head.group(2)),
                    "position": _parse_vec(head.group(3)),
                    "rpy": _parse_vec(head.group(4)),
                    "dimensions": _parse_vec(head.group(5)),
                    "circle_centre": None,
                    "circle_radius": None,
                    "grasps": [],
                }
            )
        elif (circle := _CIRCLE.match(line)) and found:
            found[-1]["circle_centre"] = _parse_vec(circle.group(1))
            found[-1]["circle_radius"] = float(circle.group(2))
        elif (grasp := _GRASP.match(line)) and found:
            found[-1]["grasps"].append(ParsedGrasp(_parse_vec(grasp.group(1)), float(grasp.group(2))))
        elif line.startswith("detect_object(") or (line and not line.startswith(" ") and found and not _HEAD.match(line)):
            break
    return [ParsedDetection(**{**d, "grasps": tuple(d["grasps"])}) for d in found]


_OBSERVED = re.compile(rf"^verify_object\('(\w+)'\): (?:OK|MISMATCH): observed at {_VEC} m")


def parse_observed_positions(text: str, name: str) -> list[np.ndarray]:
    """Object positions a detect_object or verify_object output reported for ``name``."""
    found = [d.position for d in parse_detections(text, name)]
    for line in text.splitlines():
        if (match := _OBSERVED.match(line)) and match.group(1) == name:
            found.append(_parse_vec(match.group(2)))
    return found
