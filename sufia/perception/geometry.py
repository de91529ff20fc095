"""From a pixel mask and a depth image to world points, and from world points to an oriented box.

Camera convention (see :class:`sufia.records.CameraFrame`): OpenCV pinhole, x right, y down,
z forward; ``depth`` is metric z-depth, so a pixel (u, v) with depth d is the camera point
``d * K^-1 [u, v, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from sufia.records import CameraFrame

# A pixel whose depth lies this much behind the nearest depth of the same mask in its 3x3
# neighbourhood straddles the silhouette (foreground mixed with what lies behind); it is dropped.
SILHOUETTE_DEPTH_STEP_M = 0.003
MAX_BOX_SEARCH_POINTS = 5000
# A point of a thin object with fewer than this many other points within this distance is a
# stray pixel (a highlight on an instrument above, a speck of table beside it), not the object.
ISOLATION_RADIUS_M = 0.002
MIN_NEIGHBOURS = 3
BOX_REFINEMENT_ROUNDS = 8  # at most; stops earlier once the box no longer shrinks


@dataclass(frozen=True)
class OrientedBox:
    centre: np.ndarray  # (3,)
    rotation: np.ndarray  # (3, 3) columns are the box axes, longest extent first, det = +1
    dimensions: np.ndarray  # (3,) extents along the columns of ``rotation``


def valid_depth_mask(frame: CameraFrame) -> np.ndarray:
    depth = frame.depth
    return np.isfinite(depth) & (depth > 0.0)


def drop_silhouette_pixels(depth: np.ndarray, mask: np.ndarray, step_m: float = SILHOUETTE_DEPTH_STEP_M) -> np.ndarray:
    """``mask`` without the pixels whose depth jumps behind their masked neighbours.

    Thin objects (a sub-millimetre needle wire) are one or two pixels wide, so eroding the mask
    would delete them; comparing each pixel with the nearest masked depth around it keeps the
    wire and drops only pixels that really see the background.
    """
    masked_depth = np.where(mask, depth, np.inf).astype(np.float32)
    nearest_around = cv2.erode(masked_depth, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    return mask & (depth <= nearest_around + step_m)


def occluding_pixels(depth: np.ndarray, mask: np.ndarray, step_m: float = SILHOUETTE_DEPTH_STEP_M) -> int:
    """How many pixels just outside ``mask`` are nearer the camera than the masked pixel next
    to them by more than ``step_m``: something in front of the object hides part of it."""
    masked_depth = np.where(mask, depth, 0.0).astype(np.float32)
    farthest_around = cv2.dilate(masked_depth, np.ones((3, 3), np.uint8))
    ring = ~mask & (farthest_around > 0) & (depth > 0)
    return int(np.count_nonzero(ring & (depth < farthest_around - step_m)))


def back_project(frame: CameraFrame, mask: np.ndarray) -> np.ndarray:
    """World points (N, 3) of the masked pixels that have a valid depth."""
    rows, cols = np.nonzero(mask & valid_depth_mask(frame))
    return back_project_pixels(frame, rows, cols)


def back_project_pixels(frame: CameraFrame, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """World points of the given pixels (row, column arrays), which must have a valid depth."""
    z = frame.depth[rows, cols].astype(np.float64)
    k = frame.intrinsics
    camera_points = np.column_stack(((cols - k.cx) * z / k.fx, (rows - k.cy) * z / k.fy, z))
    rotation = frame.world_from_camera[:3, :3]
    translation = frame.world_from_camera[:3, 3]
    return camera_points @ rotation.T + translation


def drop_isolated_points(points: np.ndarray, radius: float = ISOLATION_RADIUS_M, min_neighbours: int = MIN_NEIGHBOURS) -> np.ndarray:
    """``points`` without those that have fewer than ``min_neighbours`` others within ``radius``.

    Meant for thin objects (hundreds of points): a handful of stray pixels centimetres away in
    depth would otherwise stretch the box by centimetres.
    """
    if len(points) == 0:
        return points
    counts = cKDTree(points).query_ball_point(points, radius, return_length=True)
    return points[counts > min_neighbours]  # the count includes the point itself


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, axes as columns sorted by decreasing variance, singular values)."""
    mean = points.mean(axis=0)
    _, singular_values, vt = np.linalg.svd(points - mean, full_matrices=False)
    axes = vt.T
    if axes.shape[1] < 3:  # fewer than three points: complete the basis
        axes = np.linalg.qr(np.column_stack((axes, np.eye(3))))[0][:, :3]
        singular_values = np.concatenate((singular_values, np.zeros(3 - len(singular_values))))
    return mean, axes, singular_values


def _canonical_right_handed(axes: np.ndarray) -> np.ndarray:
    """Same axes with deterministic signs: the first axis's largest component positive, the third
    axis pointing up (z >= 0, or its largest component positive when horizontal), det = +1."""
    first, third = axes[:, 0].copy(), axes[:, 2].copy()
    if first[np.argmax(np.abs(first))] < 0:
        first = -first
    if third[2] < -1e-9 or (abs(third[2]) <= 1e-9 and third[np.argmax(np.abs(third))] < 0):
        third = -third
    second = np.cross(third, first)
    return np.column_stack((first, second, third))


def _box_volume(centred: np.ndarray, axes: np.ndarray) -> float:
    local = centred @ axes
    return float(np.prod(local.max(axis=0) - local.min(axis=0)))


def oriented_box(points: np.ndarray) -> OrientedBox:
    """Tight box around ``points``, axes sorted by extent (longest first).

    Starts from the principal axes (PCA) and tightens the box with OpenCV's minimum-area
    rectangle in each pair of axes in turn; unlike PCA alone this is also tight for square
    footprints and for boxes whose points are not spread evenly.
    """
    if len(points) == 0:
        raise ValueError("oriented_box needs at least one point")
    mean, axes, _ = principal_axes(points)
    # Large masks (the tissue pad) are thinned for the search; the final bounds use every point.
    centred = (points - mean)[:: max(1, len(points) // MAX_BOX_SEARCH_POINTS)]
    volume = _box_volume(centred, axes)
    for _ in range(BOX_REFINEMENT_ROUNDS):
        for first, second in ((0, 1), (0, 2), (1, 2)):
            local = centred @ axes[:, [first, second]]
            # minAreaRect works in float32; millimetres keep sub-micrometre resolution.
            _, _, angle_deg = cv2.minAreaRect((local * 1000.0).astype(np.float32))
            # The same rectangle is described by angle +- 90; the smallest turn keeps the axes in place.
            angle = np.radians((angle_deg + 45.0) % 90.0 - 45.0)
            turn = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
            axes[:, [first, second]] = axes[:, [first, second]] @ turn
        previous, volume = volume, _box_volume(centred, axes)
        if volume >= previous * (1 - 1e-6):
            break
    local = (points - mean) @ axes
    low, high = local.min(axis=0), local.max(axis=0)
    order = np.argsort(-(high - low), kind="stable")
    axes, low, high = axes[:, order], low[order], high[order]
    canonical = _canonical_right_handed(axes)
    # Re-express the bounds along the sign-fixed axes.
    signs = np.sign(np.einsum("ij,ij->j", canonical, axes))
    low, high = np.minimum(low * signs, high * signs), np.maximum(low * signs, high * signs)
    centre = mean + canonical @ ((low + high) / 2.0)
    return OrientedBox(centre=centre, rotation=canonical, dimensions=high - low)
