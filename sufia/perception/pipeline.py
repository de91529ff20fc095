"""The part every perception module shares: instance masks -> world points -> detections.

Modules differ only in how they find the pixels of an object (renderer ground truth, colour
thresholds...); everything from the mask on is here, so a comparison between modules measures
segmentation and nothing else.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from sufia.perception.base import Detection
from sufia.perception.geometry import (
    back_project,
    drop_isolated_points,
    drop_silhouette_pixels,
    occluding_pixels,
    oriented_box,
)
from sufia.perception.needle import fit_needle_circle, grasp_candidates
from sufia.records import CameraFrame

# Object classes with a circular body: they get a circle fit and grasp candidates.
CIRCULAR_CLASSES = frozenset({"needle"})
# Fewer valid pixels than this is noise, not an object (a needle at 512x512 covers ~100+).
MIN_OBJECT_PIXELS = 8
# This many pixels of something in front along an object's outline mark it as partly occluded
# (one or two can be a rendering seam).
MIN_OCCLUDING_PIXELS = 3


# Other names an instruction or an LLM uses for the scene's object classes.
ALIASES = {
    "suture_needle": "needle",
    "large_tube": "tube",
    "tube_phantom": "tube",
    "small_tube": "shunt",
    "vessel_phantom": "vessel",
    "pad": "tissue_pad",
}


def normalise_object_name(name: str, known: Iterable[str] = ()) -> str:
    """'Needle', ' suture needle ' -> 'needle'; 'tissue pad' -> 'tissue_pad'; 'needles' ->
    'needle' when 'needle' is one of the ``known`` classes."""
    cleaned = "_".join(str(name).strip().lower().replace("-", " ").split())
    cleaned = ALIASES.get(cleaned, cleaned)
    known = set(known)
    if cleaned not in known and cleaned.endswith("s") and ALIASES.get(cleaned[:-1], cleaned[:-1]) in known:
        cleaned = ALIASES.get(cleaned[:-1], cleaned[:-1])
    return cleaned


def detect_from_mask(frame: CameraFrame, mask: np.ndarray, object_class: str) -> Detection | None:
    """One detection from one instance's pixel mask; None when too little of it has depth."""
    kept = drop_silhouette_pixels(frame.depth, mask)
    points = back_project(frame, kept)
    if object_class in CIRCULAR_CLASSES:
        points = drop_isolated_points(points)
    if len(points) < MIN_OBJECT_PIXELS:
        return None
    box = oriented_box(points)
    circle = fit_needle_circle(points) if object_class in CIRCULAR_CLASSES else None
    grasps = grasp_candidates(points, circle) if circle is not None else ()
    return Detection(
        name=object_class,
        position=box.centre,
        orientation=box.rotation,
        dimensions=box.dimensions,
        pixel_count=len(points),
        circle=circle,
        grasp_candidates=grasps,
        partly_occluded=occluding_pixels(frame.depth, mask) >= MIN_OCCLUDING_PIXELS,
        points=points,
    )


def detect_from_masks(frame: CameraFrame, masks: Iterable[np.ndarray], object_class: str) -> list[Detection]:
    """Detections of every mask, ordered by world x then y so all modules list instances alike."""
    found = [d for d in (detect_from_mask(frame, m, object_class) for m in masks) if d is not None]
    return sorted(found, key=lambda d: (round(float(d.position[0]), 4), round(float(d.position[1]), 4)))
