"""Key frames with what perception found drawn on them.

The detections are recomputed from the recorded frame with the trial's own perception module
(what ``replay --offline`` does; perception is deterministic), then projected with the frame's
recorded intrinsics and pose: the oriented bounding box (yellow), the fitted needle circle (cyan),
the grasp candidates (white crosses) and the one the instrument then closed on (green ring), and,
for a verify query, the expected position with the verify tolerance (magenta ring; tolerance as
the LLM passed it, else the API default).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from sufia.records import ApiCall, ArmState, Event, FrameRecord

BOX, CIRCLE, CANDIDATE, CHOSEN, TOLERANCE = (255, 214, 0), (0, 220, 255), (255, 255, 255), (0, 230, 60), (255, 0, 200)


@dataclass
class FrameAnnotation:
    query: str | None
    call: str | None  # detect_object / verify_object
    detections: int = 0
    drawn: list[str] = field(default_factory=list)
    tolerance_m: float | None = None
    chosen_grasp: list[float] | None = None
    problem: str | None = None


def project(frame, points: np.ndarray) -> np.ndarray:
    """World points (N, 3) to pixel coordinates (N, 2) with the frame's OpenCV pose and intrinsics."""
    camera_from_world = np.linalg.inv(np.asarray(frame.world_from_camera, dtype=np.float64))
    p = (camera_from_world[:3, :3] @ np.asarray(points, dtype=np.float64).T).T + camera_from_world[:3, 3]
    k = frame.intrinsics
    return np.stack([k.fx * p[:, 0] / p[:, 2] + k.cx, k.fy * p[:, 1] / p[:, 2] + k.cy], axis=1)


def _circle_points(centre: np.ndarray, radius: float, normal: np.ndarray, n: int = 64) -> np.ndarray:
    normal = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    a = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return centre + radius * (np.outer(np.cos(angles), a) + np.outer(np.sin(angles), b))


def _box_edges(position: np.ndarray, orientation: np.ndarray, dimensions: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    half = np.asarray(dimensions) / 2
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    corners = position + (signs * half) @ np.asarray(orientation).T
    return [(corners[i], corners[j]) for i in range(8) for j in range(i + 1, 8)
            if np.count_nonzero(signs[i] != signs[j]) == 1]


def _query_calls(records: list[Any]) -> dict[int, ApiCall]:
    """Frame index -> the perception API call it was taken for (the last call before the frame)."""
    calls, last = {}, None
    for record in records:
        if isinstance(record, ApiCall):
            last = record
        elif isinstance(record, FrameRecord) and last is not None:
            calls[record.meta.frame_index] = last
    return calls


def _chosen_grasp(records: list[Any], after_s: float, candidates: list[np.ndarray]) -> np.ndarray | None:
    """The candidate nearest the jaws at the first grasp after the frame."""
    grasp = next((r for r in records if isinstance(r, Event) and r.event == "grasp" and r.sim_time_s >= after_s), None)
    if grasp is None or not candidates:
        return None
    arm = grasp.detail.get("arm")
    states = [r for r in records if isinstance(r, ArmState) and r.arm == arm and r.sim_time_s <= grasp.sim_time_s + 1e-9]
    if not states:
        return None
    tip = states[-1].tip_position
    return min(candidates, key=lambda c: float(np.linalg.norm(c[:2] - tip[:2])))


def draw_detections(record: FrameRecord, records: list[Any], perception_name: str,
                    call: ApiCall | None) -> tuple[np.ndarray, FrameAnnotation]:
    from sufia.planner.api import DEFAULT_VERIFY_TOLERANCE_M

    frame, meta = record.frame, record.meta
    note = FrameAnnotation(meta.query, call.function if call else None)
    image = Image.fromarray(np.ascontiguousarray(frame.rgb, dtype=np.uint8), "RGB")
    draw = ImageDraw.Draw(image)
    if not meta.query:
        return np.asarray(image), note
    try:
        from sufia.perception.base import get_perception

        detections = get_perception(perception_name).detect(frame, meta.query)
    except Exception as exc:  # noqa: BLE001 - the frame is still shown, with the reason no overlay is
        note.problem = f"detections not recomputed ({type(exc).__name__}: {exc})"
        return np.asarray(image), note
    note.detections = len(detections)
    candidates = []
    for detection in detections:
        for a, b in _box_edges(detection.position, detection.orientation, detection.dimensions):
            (u0, v0), (u1, v1) = project(frame, np.stack([a, b]))
            draw.line([(u0, v0), (u1, v1)], fill=BOX, width=2)
        note.drawn.append("box")
        if detection.circle is not None:
            ring = project(frame, _circle_points(detection.circle.centre, detection.circle.radius, detection.circle.normal))
            draw.line([tuple(p) for p in ring] + [tuple(ring[0])], fill=CIRCLE, width=2)
            note.drawn.append("circle")
        for candidate in detection.grasp_candidates:
            (u, v), = project(frame, candidate.position[None])
            draw.line([(u - 6, v - 6), (u + 6, v + 6)], fill=CANDIDATE, width=2)
            draw.line([(u - 6, v + 6), (u + 6, v - 6)], fill=CANDIDATE, width=2)
            candidates.append(np.asarray(candidate.position))
        if detection.grasp_candidates:
            note.drawn.append("grasp candidates")
    if call is not None and call.function == "detect_object":
        chosen = _chosen_grasp(records, meta.sim_time_s, candidates)
        if chosen is not None:
            (u, v), = project(frame, chosen[None])
            draw.ellipse([u - 10, v - 10, u + 10, v + 10], outline=CHOSEN, width=3)
            note.chosen_grasp = [round(float(x), 4) for x in chosen]
            note.drawn.append("chosen grasp")
    if call is not None and call.function == "verify_object":
        expected = call.arguments.get("expected_position")
        tolerance = float(call.arguments.get("tolerance", DEFAULT_VERIFY_TOLERANCE_M))
        note.tolerance_m = tolerance
        if expected is not None:
            centre = np.asarray(expected, dtype=np.float64)
            ring = project(frame, _circle_points(centre, tolerance, np.array([0.0, 0.0, 1.0])))
            draw.line([tuple(p) for p in ring] + [tuple(ring[0])], fill=TOLERANCE, width=2)
            note.drawn.append("verify tolerance")
    return np.asarray(image), note


def annotated_frames(records: list[Any], perception_name: str) -> dict[int, tuple[np.ndarray, FrameAnnotation]]:
    calls = _query_calls(records)
    return {r.meta.frame_index: draw_detections(r, records, perception_name, calls.get(r.meta.frame_index))
            for r in records if isinstance(r, FrameRecord) and r.meta.reason == "perception"}
