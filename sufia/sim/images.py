"""Camera frames as pictures for a person: normalised depth and colour-coded segmentation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from sufia.records import CameraFrame

# Distinct colours for instance ids 0, 1, 2, ... (tab10-like); background is black.
_INSTANCE_COLOURS = np.array(
    [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
        [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    ],
    dtype=np.uint8,
)


def depth_image(depth: np.ndarray) -> np.ndarray:
    """8-bit grey image, near = bright, over the range of valid (> 0) depths."""
    valid = depth > 0
    if not valid.any():
        return np.zeros(depth.shape, dtype=np.uint8)
    near, far = float(depth[valid].min()), float(depth[valid].max())
    scaled = np.zeros(depth.shape, dtype=np.float64)
    scaled[valid] = 1.0 - (depth[valid] - near) / max(far - near, 1e-9)
    return np.round(40 + 215 * scaled * valid).astype(np.uint8) * valid.astype(np.uint8)


def segmentation_image(segmentation: np.ndarray) -> np.ndarray:
    out = np.zeros(segmentation.shape + (3,), dtype=np.uint8)
    mask = segmentation >= 0
    out[mask] = _INSTANCE_COLOURS[segmentation[mask] % len(_INSTANCE_COLOURS)]
    return out


def instance_colours(labels: dict[int, str]) -> dict[str, list[int]]:
    return {f"{i}:{name}": _INSTANCE_COLOURS[i % len(_INSTANCE_COLOURS)].tolist() for i, name in sorted(labels.items())}


def write_frame_images(frame: CameraFrame, out_dir: Path) -> dict[str, str]:
    """Write rgb.png, depth.png and segmentation.png; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"rgb": out_dir / "rgb.png", "depth": out_dir / "depth.png", "segmentation": out_dir / "segmentation.png"}
    Image.fromarray(frame.rgb).save(paths["rgb"])
    Image.fromarray(depth_image(frame.depth)).save(paths["depth"])
    Image.fromarray(segmentation_image(frame.segmentation)).save(paths["segmentation"])
    return {k: str(v) for k, v in paths.items()}
