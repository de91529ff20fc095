"""Re-joining the pieces of one thin object that an instrument in front of it cuts apart.

A needle held in the jaws is seen as two arcs with the jaw between them. Two pieces are one
object when the gap between their nearest pixels is short in the world and the image there
shows the instrument (dark grey-black in the palette) rather than the background.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from sufia.perception.geometry import back_project_pixels
from sufia.records import CameraFrame

MAX_OCCLUDED_GAP_M = 0.02  # the 8 mm shaft and the jaws, seen obliquely, hide up to about this much
MAX_GAP_PX = 120  # pieces further apart in the image are never joined (no depth lookups)
MIN_OCCLUDER_FRACTION = 0.6  # of the gap's pixels that must show the instrument
# Instrument pixels: dark and unsaturated (palette "instrument", "instrument_joint").
INSTRUMENT_MAX_VALUE = 90
OUTLINE_SLACK_PX = 3
INSTRUMENT_MAX_SATURATION = 80
THIN_GROUPING_PX = 15  # ~6 mm on the pad at the workspace camera's distance


def instrument_mask(rgb: np.ndarray) -> np.ndarray:
    """Instrument pixels, grown by a few pixels: a cut end lies on the instrument's outline, so
    the straight gap between two cut ends can run along that outline."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    dark = (hsv[..., 2] <= INSTRUMENT_MAX_VALUE) & (hsv[..., 1] <= INSTRUMENT_MAX_SATURATION)
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * OUTLINE_SLACK_PX + 1, 2 * OUTLINE_SLACK_PX + 1))
    return cv2.dilate(dark.astype(np.uint8), grow) > 0


def _occluded_between(frame: CameraFrame, occluder: np.ndarray, a: np.ndarray, b: np.ndarray, tree_b: cKDTree) -> bool:
    """Whether pieces with pixels ``a`` and ``b`` ((N, 2) row, column) are one hidden object."""
    distances, indices = tree_b.query(a, distance_upper_bound=MAX_GAP_PX)
    if not np.isfinite(distances).any():
        return False
    best = int(np.argmin(distances))
    pixel_a, pixel_b = a[best], b[indices[best]]
    ends = np.vstack((pixel_a, pixel_b))
    if not (frame.depth[ends[:, 0], ends[:, 1]] > 0).all():
        return False
    world = back_project_pixels(frame, ends[:, 0], ends[:, 1])
    if np.linalg.norm(world[0] - world[1]) > MAX_OCCLUDED_GAP_M:
        return False
    steps = int(np.abs(pixel_b - pixel_a).max())
    if steps < 2:
        return True
    line = np.round(np.linspace(pixel_a, pixel_b, steps + 1)[1:-1]).astype(int)
    return float(occluder[line[:, 0], line[:, 1]].mean()) >= MIN_OCCLUDER_FRACTION


def merge_occluded_pieces(frame: CameraFrame, pieces: list[np.ndarray]) -> list[np.ndarray]:
    """``pieces`` with those an instrument separates merged (union-find over pairs, in order)."""
    if len(pieces) < 2:
        return pieces
    occluder = instrument_mask(frame.rgb)
    pixels = [np.argwhere(piece) for piece in pieces]
    trees = [cKDTree(p) for p in pixels]
    parent = list(range(len(pieces)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(pieces)):
        for j in range(i + 1, len(pieces)):
            if root(i) != root(j) and _occluded_between(frame, occluder, pixels[i], pixels[j], trees[j]):
                parent[root(j)] = root(i)
    merged: dict[int, np.ndarray] = {}
    for i, piece in enumerate(pieces):
        r = root(i)
        merged[r] = merged[r] | piece if r in merged else piece
    return [merged[r] for r in sorted(merged)]


def object_masks(pixels: np.ndarray, thin: bool, frame: CameraFrame | None) -> list[np.ndarray]:
    """Boolean masks, one per object, from a uint8 mask of one class's pixels. A jaw lying across a
    thin object (a needle) cuts it into pieces: pieces within THIN_GROUPING_PX are one object, and,
    given the frame, pieces an instrument splits further apart are re-joined."""
    if thin:
        grouping = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (THIN_GROUPING_PX, THIN_GROUPING_PX))
        groups = cv2.dilate(pixels, grouping)
    else:
        groups = pixels
    count, labels = cv2.connectedComponents(groups, connectivity=8)
    # Label 0 is the background; grouping only decides which pixels form one object.
    masks = [(labels == index) & (pixels > 0) for index in range(1, count)]
    if thin and frame is not None:
        masks = merge_occluded_pieces(frame, masks)
    return masks
