"""`color`: objects found from the RGB image alone (HSV thresholds), located with depth.

No simulator ground truth is used: the segmentation image and labels of the frame are never
read. Each object class has HSV ranges (OpenCV scale: H 0-179, S and V 0-255) matching the
scene palette; a class mask is cleaned with morphology and split into connected components,
one detection per component, except that the pieces of a needle an instrument cuts apart are
re-joined (sufia.perception.occlusion). Known limits: a needle touching a vessel, shunt or tube
is taken for that object's highlight; thresholds assume the project palette and lights.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sufia.errors import UnknownName
from sufia.perception.base import Detection, PerceptionModule
from sufia.perception.occlusion import object_masks
from sufia.perception.pipeline import detect_from_masks, normalise_object_name
from sufia.records import CameraFrame


@dataclass(frozen=True)
class HsvRange:
    hue: tuple[int, int]
    saturation: tuple[int, int]
    value: tuple[int, int]


@dataclass(frozen=True)
class ColorClass:
    ranges: tuple[HsvRange, ...]
    thin: bool  # sub-pixel-wide objects: no opening, it would erase them
    min_pixels: int
    # For thin bright objects: pixels must also be brighter than their surroundings (white
    # top-hat of the darkest RGB channel, this kernel size, at least this much). This tells a
    # wire from broad grey or white surfaces (an arm, a cover, a specular patch).
    tophat_kernel_px: int = 0
    tophat_min: int = 0
    edge_grow: bool = False  # add the blended one-pixel rim around the core (thin objects)


# Tuned on rendered frames of the scene palette (table dark grey-green, tissue pad red/pink,
# needle near-white, vessel yellow, shunt blue, tube light green, arms dark grey-black) and on
# the task scenes (sufia/sim/palette.py; the vessel's clamps are bronze).
COLOR_CLASSES: dict[str, ColorClass] = {
    "needle": ColorClass(
        (HsvRange((0, 179), (0, 70), (130, 255)),), thin=True, min_pixels=15, tophat_kernel_px=11, tophat_min=25, edge_grow=True
    ),
    # The vessel (hue ~26) and its bronze spring clamps (hue ~16) are told apart by hue alone.
    "vessel": ColorClass((HsvRange((20, 40), (100, 255), (60, 255)),), thin=False, min_pixels=40),
    "clamp": ColorClass((HsvRange((8, 18), (100, 255), (40, 255)),), thin=False, min_pixels=40),
    "shunt": ColorClass((HsvRange((95, 135), (80, 255), (50, 255)),), thin=False, min_pixels=40),
    # The table is grey-green too (hue ~71, dimmer): hue and brightness keep them apart.
    "tube": ColorClass((HsvRange((35, 66), (25, 255), (120, 255)),), thin=False, min_pixels=40),
    "tissue_pad": ColorClass(
        (HsvRange((0, 10), (60, 255), (80, 255)), HsvRange((165, 179), (60, 255), (80, 255))), thin=False, min_pixels=200
    ),
}
# Specular highlights are near-white, like the needle. A near-white region touching a coloured
# object (within this margin) is that object's highlight: it belongs to the object, never to a
# needle. (So a needle lying against a vessel, shunt or tube is not reported by this module.)
HIGHLIGHT_MARGIN_PX = 3
# The rim pixels a wire shares with the pad behind it (see _with_blended_edge).
EDGE_TOPHAT_MIN = 12
EDGE_MAX_SATURATION = 120
EDGE_MIN_VALUE = 100
CLOSING_PX = 9
MIN_FRAGMENT_PX = 5  # a piece of a needle cut by a jaw is longer than this
_COLOURED_OBJECTS = ("vessel", "shunt", "tube")


def class_mask(hsv: np.ndarray, color_class: ColorClass) -> np.ndarray:
    mask = np.zeros(hsv.shape[:2], dtype=np.uint8)
    for r in color_class.ranges:
        low = np.array([r.hue[0], r.saturation[0], r.value[0]], dtype=np.uint8)
        high = np.array([r.hue[1], r.saturation[1], r.value[1]], dtype=np.uint8)
        mask |= cv2.inRange(hsv, low, high)  # type: ignore[arg-type]  # cv2's stubs type every Mat integer|floating
    return mask


def _clean(mask: np.ndarray, thin: bool) -> np.ndarray:
    small = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    if thin:
        # Bridge one-pixel breaks along a thin wire; never open (that would delete it).
        return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, small)
    opened = cv2.morphologyEx(mask, cv2.MORPH_OPEN, small)
    # Closing fills the desaturated specular stripe along a lit cylinder, which would otherwise
    # split one object into two components.
    return cv2.morphologyEx(opened, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (CLOSING_PX, CLOSING_PX)))


def _without_specks(mask: np.ndarray) -> np.ndarray:
    """``mask`` without components of fewer than MIN_FRAGMENT_PX pixels (lone highlight pixels)."""
    count, components, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    labels = np.asarray(components, dtype=np.intp)  # cv2's stubs type it Mat | ndarray, which numpy's indexing refuses
    keep = np.zeros(count, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= MIN_FRAGMENT_PX
    return np.where(keep[labels], mask, 0).astype(np.uint8)


def _highlights_touching(hsv: np.ndarray, coloured: np.ndarray) -> np.ndarray:
    """Near-white connected regions that touch ``coloured`` (uint8 mask, 0 or 255)."""
    highlight = class_mask(hsv, COLOR_CLASSES["needle"])
    count, components = cv2.connectedComponents(highlight, connectivity=8)
    labels = np.asarray(components, dtype=np.intp)
    size = 2 * HIGHLIGHT_MARGIN_PX + 1
    near = cv2.dilate(coloured, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))) > 0
    touching = np.zeros(count, dtype=bool)
    touching[np.unique(labels[near & (highlight > 0)])] = True
    touching[0] = False
    return np.where(touching[labels], 255, 0).astype(np.uint8)


def _brightness_above_surroundings(rgb: np.ndarray, spec: ColorClass) -> np.ndarray:
    """White top-hat of the darkest RGB channel: how much brighter than its surroundings."""
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (spec.tophat_kernel_px, spec.tophat_kernel_px))
    red, green, blue = cv2.split(rgb)  # much faster than rgb.min(axis=2)
    return cv2.morphologyEx(cv2.min(cv2.min(red, green), blue), cv2.MORPH_TOPHAT, kernel)


def _with_blended_edge(hsv: np.ndarray, tophat: np.ndarray, core: np.ndarray) -> np.ndarray:
    """``core`` plus the one-pixel rim where the wire blends with what lies behind it: paler
    and more saturated than the core, still brighter than the surroundings."""
    rim = cv2.dilate(core, np.ones((3, 3), np.uint8)) & cv2.bitwise_not(core)  # type: ignore[operator]  # uint8 masks; cv2's stubs say integer|floating
    brighter = tophat >= EDGE_TOPHAT_MIN
    pale = (hsv[..., 1] <= EDGE_MAX_SATURATION) & (hsv[..., 2] >= EDGE_MIN_VALUE)
    return core | np.where((rim > 0) & brighter & pale, 255, 0).astype(np.uint8)


def class_pixels(rgb: np.ndarray, hsv: np.ndarray, object_class: str) -> np.ndarray:
    """Pixels of ``object_class`` (uint8 mask) before morphology."""
    spec = COLOR_CLASSES[object_class]
    raw = class_mask(hsv, spec)
    tophat = _brightness_above_surroundings(rgb, spec) if spec.tophat_kernel_px else None
    if tophat is not None:
        raw &= np.where(tophat >= spec.tophat_min, 255, 0).astype(np.uint8)
    if object_class == "needle":
        coloured = np.zeros_like(raw)
        for other in _COLOURED_OBJECTS:
            coloured |= class_mask(hsv, COLOR_CLASSES[other])
        raw &= cv2.bitwise_not(_highlights_touching(hsv, coloured))
    elif object_class in _COLOURED_OBJECTS:
        raw |= _highlights_touching(hsv, raw)
    if spec.edge_grow and tophat is not None:
        raw = _with_blended_edge(hsv, tophat, raw)
    return raw


def segment_class(frame: CameraFrame, object_class: str) -> list[np.ndarray]:
    """Boolean masks, one per object of ``object_class``, from the frame's RGB (and, to re-join
    a needle cut by an instrument, its depth); never its segmentation."""
    rgb = frame.rgb
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    spec = COLOR_CLASSES[object_class]
    raw = class_pixels(rgb, hsv, object_class)
    cleaned = _clean(raw, spec.thin)
    if spec.thin:
        cleaned = _without_specks(cleaned)
    masks = object_masks(cleaned, spec.thin, frame)
    return [mask for mask in masks if np.count_nonzero(mask) >= spec.min_pixels]


class ColorPerception(PerceptionModule):
    name = "color"
    uses_ground_truth_masks = False

    def detect(self, frame: CameraFrame, object_name: str) -> list[Detection]:
        wanted = normalise_object_name(object_name, COLOR_CLASSES)
        if wanted not in COLOR_CLASSES:
            raise UnknownName("object for the color perception module", object_name, sorted(COLOR_CLASSES))
        return detect_from_masks(frame, segment_class(frame, wanted), wanted)
