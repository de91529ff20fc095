"""`sim-segmentation`: object masks straight from the renderer's instance segmentation.

This is the paper's "Isaac Sim camera" row: perfect masks, so its errors are those of depth,
back-projection and fitting alone.
"""

from __future__ import annotations

from sufia.perception.base import Detection, PerceptionModule
from sufia.perception.pipeline import detect_from_masks, normalise_object_name
from sufia.records import CameraFrame


class SimSegmentationPerception(PerceptionModule):
    name = "sim-segmentation"
    uses_ground_truth_masks = True

    def detect(self, frame: CameraFrame, object_name: str) -> list[Detection]:
        classes = {i: normalise_object_name(label) for i, label in frame.labels.items()}
        wanted = normalise_object_name(object_name, classes.values())
        instance_ids = sorted(i for i, label in classes.items() if label == wanted)
        masks = (frame.segmentation == instance_id for instance_id in instance_ids)
        return detect_from_masks(frame, masks, wanted)
