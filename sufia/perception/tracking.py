"""Where a partly hidden object is, from its visible part and an earlier full view of it.

A needle held in the jaws is partly hidden by them, so the box of its visible part can sit up to
about a centimetre from the box of the whole needle, the position the planner knows and expects
(it moves rigidly with the gripper). Registering the visible points onto the points of the last
unoccluded view of the same object (translation-only ICP, from the fitted circles' offset or the
boxes' when there is no circle) gives the displacement of the whole object, and so where its
whole box is now: the same quantity detect_object printed before, free of the bias the jaws
cause. The held object is carried without turning (move_gripper keeps the yaw), so translation
suffices; a registration whose points do not fit (a rotated or different object) is not used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from sufia.perception.base import Detection

ICP_ITERATIONS = 12
MAX_POINTS = 800  # subsample: enough for a sub-millimetre translation, cheap on a loaded CPU
FIT_RESIDUAL_M = 0.0015  # median nearest-neighbour distance of a good registration (wire radius ~0.5 mm)
TRIM_FRACTION = 0.8  # registration uses the best 80 % of correspondences (the jaws' edge is ragged)


@dataclass(frozen=True)
class Registration:
    position: np.ndarray  # where the whole object's box centre is now
    residual_m: float


def _subsample(points: np.ndarray) -> np.ndarray:
    return points[:: max(1, len(points) // MAX_POINTS)]


def register(visible: Detection, reference: Detection) -> Registration | None:
    """The whole object's box centre now, from ``visible`` registered onto ``reference``."""
    if visible.points is None or reference.points is None or len(visible.points) < 12:
        return None
    target = _subsample(np.asarray(reference.points, dtype=float))
    moving = _subsample(np.asarray(visible.points, dtype=float))
    tree = cKDTree(target)
    if visible.circle is not None and reference.circle is not None:
        shift = visible.circle.centre - reference.circle.centre
    else:
        shift = visible.position - reference.position
    for _ in range(ICP_ITERATIONS):
        distances, nearest = tree.query(moving - shift)
        keep = distances <= np.quantile(distances, TRIM_FRACTION)
        update = np.mean(moving[keep] - shift - target[nearest[keep]], axis=0)
        shift = shift + update
        if np.linalg.norm(update) < 1e-5:
            break
    distances, _ = tree.query(moving - shift)
    residual = float(np.median(distances))
    if residual > FIT_RESIDUAL_M:
        return None
    return Registration(position=reference.position + shift, residual_m=residual)
