"""The store as a segmentation data set: recorded frames with their labels, as PNG files and a manifest.

``sufia perception dataset --where "task=needle_lift" --out DIR`` writes, for every camera frame
of every matching trial::

    DIR/manifest.json              classes, depth scale, and one entry per frame (below)
    DIR/rgb/<name>.png             the colour image, 8-bit RGB
    DIR/depth/<name>.png           z-depth, 16-bit, in units of ``depth_scale_m`` (0.1 mm); 0 = none
    DIR/instances/<name>.png       16-bit instance ids: 0 background, 1..n the frame's instances
    DIR/classes/<name>.png         8-bit class ids of the ONNX contract (needle 1, vessel 2, shunt 3, tube 4)

A manifest frame names its files, its trial (id, task, variant, seed, perturbations), the frame's
index, reason, query and sim time, the intrinsics and camera pose, and its instances: instance
number in the PNG -> the recorded label and the contract class (or null for table, pad, arms...).
``<name>`` is ``<trial id>-<frame index>``. The directory is written fresh: an existing
manifest there is refused, so one data set never mixes two exports.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sufia.errors import UsageError
from sufia.perception.onnx_model import CLASS_IDS
from sufia.perception.pipeline import normalise_object_name
from sufia.records import CameraFrame, FrameRecord

DATASET_FORMAT = "sufia-segmentation-1"
DEPTH_SCALE_M = 0.0001  # one step of the 16-bit depth PNG
MANIFEST = "manifest.json"


def contract_class(label: str) -> str | None:
    """The ONNX contract's class of a recorded label ('needle', 'small_tube' -> 'shunt'), else None."""
    name = normalise_object_name(label, CLASS_IDS)
    return name if name in CLASS_IDS and name != "background" else None


def frame_images(frame: CameraFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, str]]:
    """(instance ids uint16, class ids uint8, depth uint16, instance number -> label) of a frame."""
    instances = np.zeros(frame.segmentation.shape, dtype=np.uint16)
    classes = np.zeros(frame.segmentation.shape, dtype=np.uint8)
    numbered: dict[int, str] = {}
    for number, (instance_id, label) in enumerate(sorted(frame.labels.items()), start=1):
        pixels = frame.segmentation == instance_id
        instances[pixels] = number
        numbered[number] = label
        object_class = contract_class(label)
        if object_class is not None:
            classes[pixels] = CLASS_IDS[object_class]
    depth = np.nan_to_num(frame.depth.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    depth_steps = np.clip(np.round(depth / DEPTH_SCALE_M), 0, np.iinfo(np.uint16).max).astype(np.uint16)
    return instances, classes, depth_steps, numbered


def _write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def export_dataset(store, trial_ids: Iterable[str], out: Path) -> dict[str, Any]:
    """Write every camera frame of the trials to ``out``; returns the manifest written."""
    out = Path(out)
    if (out / MANIFEST).exists():
        raise UsageError(f"{out} already holds a data set ({MANIFEST}); give a new --out directory")
    for sub in ("rgb", "depth", "instances", "classes"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    frames: list[dict[str, Any]] = []
    trial_count = 0
    for trial_id in trial_ids:
        trial = store.read_trial(trial_id)
        header = trial.header
        records = [r for r in trial.records if isinstance(r, FrameRecord)]
        trial_count += bool(records)
        for record in records:
            frame, meta = record.frame, record.meta
            name = f"{trial_id}-{meta.frame_index}"
            instances, classes, depth, numbered = frame_images(frame)
            _write_png(out / "rgb" / f"{name}.png", cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
            _write_png(out / "depth" / f"{name}.png", depth)
            _write_png(out / "instances" / f"{name}.png", instances)
            _write_png(out / "classes" / f"{name}.png", classes)
            frames.append({
                "name": name,
                "rgb": f"rgb/{name}.png", "depth": f"depth/{name}.png",
                "instances": f"instances/{name}.png", "classes": f"classes/{name}.png",
                "trial_id": trial_id, "task": header.task, "variant": header.variant, "seed": header.seed,
                "perturbations": header.scenario.get("perturbations", []),
                "frame_index": meta.frame_index, "reason": meta.reason, "query": meta.query,
                "sim_time_s": frame.sim_time_s, "camera": frame.camera_name,
                "intrinsics": asdict(frame.intrinsics),
                "world_from_camera": np.asarray(frame.world_from_camera).tolist(),
                "objects": {str(n): {"label": label, "class": contract_class(label)} for n, label in numbered.items()},
            })
    if not frames:
        raise UsageError("no recorded camera frames in the matching trials")
    manifest = {"format": DATASET_FORMAT, "classes": CLASS_IDS, "depth_scale_m": DEPTH_SCALE_M,
                "trials": trial_count, "frames": frames}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return manifest


def read_manifest(data: Path) -> dict[str, Any]:
    path = Path(data) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{data} is not a data set: no {MANIFEST} (write one with `sufia perception dataset`)") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"{path} is not valid JSON: {exc}") from None
    if manifest.get("format") != DATASET_FORMAT or not manifest.get("frames"):
        raise UsageError(f"{path}: not a {DATASET_FORMAT} manifest with frames")
    return manifest


def load_frame_arrays(data: Path, entry: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """(RGB uint8 (H, W, 3), class ids uint8 (H, W)) of one manifest frame."""
    bgr = cv2.imread(str(Path(data) / entry["rgb"]), cv2.IMREAD_COLOR)
    classes = cv2.imread(str(Path(data) / entry["classes"]), cv2.IMREAD_UNCHANGED)
    if bgr is None or classes is None:
        raise UsageError(f"data set {data}: cannot read the images of frame {entry.get('name')!r}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), classes
