"""Needle geometry from world points: a RANSAC circle in the needle's plane and grasp candidates.

Grasp yaw convention (what :attr:`GraspCandidate.yaw` means everywhere in sufia): the gripper
points straight down (approach along world -z) and the jaws close along a horizontal direction
``(cos yaw, sin yaw, 0)``, i.e. ``yaw`` is the angle about world +z from the world +x axis to the
jaw closing direction. Closing along +d and -d is the same grasp, so yaw is wrapped to
[-pi/2, pi/2). For a needle the jaws close across the wire: the closing direction is the
horizontal direction perpendicular to the wire's local tangent (the radial direction of a flat
needle).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sufia.perception.base import CircleFit, GraspCandidate
from sufia.perception.geometry import principal_axes

if TYPE_CHECKING:
    from skimage.measure import CircleModel

# Points of the wire's visible surface lie up to one wire radius (0.4-0.8 mm) off its centre line.
CIRCLE_INLIER_DISTANCE_M = 0.001
MIN_RADIUS_M, MAX_RADIUS_M = 0.003, 0.1
MIN_CIRCLE_POINTS = 12
RANSAC_TRIALS = 200  # at most; RANSAC stops once it is this sure it has seen an all-inlier sample:
RANSAC_CONFIDENCE = 0.999
RANSAC_SEED = 0  # fixed: the same frame always gives the same fit
MAX_RANSAC_POINTS = 1500
# Grasp points as fractions of the visible arc, middle first, then pairs further out (a handover
# needs two grasps far apart); all away from the tip and the swage end.
GRASP_ARC_FRACTIONS = (0.5, 0.3, 0.7, 0.15, 0.85)
GRASP_WINDOW_FRACTION = 0.05  # half-width of the arc window whose points define one grasp point
GRASP_WINDOW_MIN_M = 0.003  # ... but at least this much wire either side, for a steady tangent


def wrap_yaw(angle: float) -> float:
    """Angle of an undirected horizontal direction, in [-pi/2, pi/2)."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def needle_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin, 3x3 basis with columns u, v, normal); the normal points up.

    A nearly straight needle does not define a plane by itself; then the plane is taken through
    its axis and the vertical projection of world z, i.e. the needle is assumed to lie flat.
    """
    origin, axes, singular = principal_axes(points)
    first = axes[:, 0]
    if singular[1] < 0.15 * singular[0]:
        normal = np.array([0.0, 0.0, 1.0]) - first * first[2]
        if np.linalg.norm(normal) < 1e-6:
            normal = axes[:, 2]
        normal = normal / np.linalg.norm(normal)
    else:
        normal = axes[:, 2]
    if normal[2] < 0:
        normal = -normal
    u = first - normal * float(first @ normal)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    return origin, np.column_stack((u, v, normal))


def _radius_is_plausible(model: CircleModel, *_data) -> bool:
    return MIN_RADIUS_M <= float(model.radius) <= MAX_RADIUS_M


def fit_needle_circle(points: np.ndarray) -> CircleFit | None:
    """RANSAC circle (scikit-image) of the points projected into their plane; None if too few."""
    if len(points) < MIN_CIRCLE_POINTS:
        return None
    from skimage.measure import CircleModel, ransac  # ~0.5 s of imports (scipy.optimize): only when a needle is fitted

    origin, basis = needle_plane(points)
    planar = (points - origin) @ basis[:, :2]
    sample = planar[:: max(1, len(planar) // MAX_RANSAC_POINTS)]
    model, _ = ransac(
        sample,
        CircleModel,
        min_samples=3,
        residual_threshold=CIRCLE_INLIER_DISTANCE_M,
        is_model_valid=_radius_is_plausible,
        max_trials=RANSAC_TRIALS,
        stop_probability=RANSAC_CONFIDENCE,
        rng=RANSAC_SEED,
    )
    if model is None:
        return None
    inliers = np.abs(model.residuals(planar)) < CIRCLE_INLIER_DISTANCE_M
    refined = CircleModel.from_estimate(planar[inliers]) if inliers.sum() >= 3 else model
    if refined and _radius_is_plausible(refined):
        model = refined
        inliers = np.abs(model.residuals(planar)) < CIRCLE_INLIER_DISTANCE_M
    centre_uv = np.asarray(model.center, dtype=float)
    centre = origin + basis[:, :2] @ centre_uv
    return CircleFit(
        centre=centre,
        radius=float(model.radius),
        normal=basis[:, 2].copy(),
        inlier_ratio=float(inliers.mean()),
    )


def _arc_angles(points: np.ndarray, circle: CircleFit) -> tuple[np.ndarray, float, float]:
    """(angle of each point about the circle centre, arc start, arc span), in the circle's plane."""
    _, basis = _circle_basis(circle)
    offsets = points - circle.centre
    angles = np.arctan2(offsets @ basis[:, 1], offsets @ basis[:, 0])
    ordered = np.sort(angles)
    gaps = np.diff(np.concatenate((ordered, [ordered[0] + 2 * math.pi])))
    widest = int(np.argmax(gaps))
    start = ordered[(widest + 1) % len(ordered)]
    return angles, float(start), float(2 * math.pi - gaps[widest])


def _circle_basis(circle: CircleFit) -> tuple[np.ndarray, np.ndarray]:
    normal = circle.normal / np.linalg.norm(circle.normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, normal)
    u /= np.linalg.norm(u)
    return circle.centre, np.column_stack((u, np.cross(normal, u), normal))


def grasp_candidates(points: np.ndarray, circle: CircleFit) -> tuple[GraspCandidate, ...]:
    """A few grasp points on the needle body (middle of the visible arc first) with jaw yaw.

    Each point is the median of the measured points in a short window of the arc, so it lies on
    the wire even where the circle fits an irregular needle poorly; the tangent there is the
    principal axis of those points (the circle's tangent when the window is too sparse).
    """
    angles, start, span = _arc_angles(points, circle)
    _, basis = _circle_basis(circle)
    window = max(GRASP_WINDOW_FRACTION * span, GRASP_WINDOW_MIN_M / circle.radius)
    candidates = []
    for fraction in GRASP_ARC_FRACTIONS:
        target = start + fraction * span
        distance = np.abs((angles - target + math.pi) % (2 * math.pi) - math.pi)
        nearby = points[distance <= window]
        if len(nearby) == 0:
            continue
        position = np.median(nearby, axis=0)
        if len(nearby) >= 5:
            tangent = principal_axes(nearby)[1][:, 0]
        else:
            tangent = -math.sin(target) * basis[:, 0] + math.cos(target) * basis[:, 1]
        closing_yaw = math.atan2(tangent[1], tangent[0]) + math.pi / 2
        candidates.append(GraspCandidate(position=position, yaw=wrap_yaw(closing_yaw)))
    return tuple(candidates)
