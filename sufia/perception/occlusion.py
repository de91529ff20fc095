"""Re-joining the pieces of one thin object that an instrument in front of it cuts apart.

A needle held in the jaws is seen as two arcs with the jaw between them. Two pieces are one
object when the gap between their nearest pixels is short in the world and the image there
shows the instrument (dark grey-black in the palette) rather than the background.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from sufia.perception.geometry import back_project
from sufia.sim.types import CameraFrame

MAX_OCCLUDED_GAP_M = 0.02  # the 8 mm shaft and the jaws, seen obliquely, hide up to about this much
MIN_OCCLUDER_FRACTION = 0.6  # of the gap's pixels that must show the instrument
# Instrument pixels: dark and unsaturated (palette "instrument", "instrument_joint").
INSTRUMENT_MAX_VALUE = 90
INSTRUMENT_MAX_SATURATION = 80


def instrument_mask(rgb: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return (hsv[..., 2] <= INSTRUMENT_MAX_VALUE) & (hsv[..., 1] <= INSTRUMENT_MAX_SATURATION)


def _closest_pixels(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pixels_a, pixels_b = np.argwhere(a), np.argwhere(b)
    distances, indices = cKDTree(pixels_b).query(pixels_a)
    best = int(np.argmin(distances))
    return pixels_a[best], pixels_b[indices[best]]


def _occluded_between(frame: CameraFrame, occluder: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether pieces ``a`` and ``b`` (boolean masks) are one object hidden in between."""
    pixel_a, pixel_b = _closest_pixels(a, b)
    points = []
    for pixel in (pixel_a, pixel_b):
        single = np.zeros(a.shape, dtype=bool)
        single[tuple(pixel)] = True
        points.append(back_project(frame, single))
    if any(len(p) == 0 for p in points) or np.linalg.norm(points[0][0] - points[1][0]) > MAX_OCCLUDED_GAP_M:
        return False
    steps = int(np.ceil(np.abs(pixel_b - pixel_a).max()))
    if steps < 2:
        return True
    line = np.round(np.linspace(pixel_a, pixel_b, steps + 1)[1:-1]).astype(int)
    return float(occluder[line[:, 0], line[:, 1]].mean()) >= MIN_OCCLUDER_FRACTION


def merge_occluded_pieces(frame: CameraFrame, pieces: list[np.ndarray]) -> list[np.ndarray]:
    """``pieces`` with those an instrument separates merged (union-find over pairs, in order)."""
    if len(pieces) < 2:
        return pieces
    occluder = instrument_mask(frame.rgb)
    parent = list(range(len(pieces)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(pieces)):
        for j in range(i + 1, len(pieces)):
            if root(i) != root(j) and _occluded_between(frame, occluder, pieces[i], pieces[j]):
                parent[root(j)] = root(i)
    merged: dict[int, np.ndarray] = {}
    for i, piece in enumerate(pieces):
        r = root(i)
        merged[r] = merged[r] | piece if r in merged else piece
    return [merged[r] for r in sorted(merged)]
