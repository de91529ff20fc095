"""Camera frames as pictures for a person: normalised depth and colour-coded segmentation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from sufia.records import CameraFrame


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
    """Instance ids as fixed colours, background black: the one colouring of segmentation for people
    (``sufia sim render``, the audit's key frames). Knuth's multiplicative hash of id + 1, so that
    id 0 is not black and neighbouring ids differ visibly, for any number of instances."""
    ids = np.asarray(segmentation, dtype=np.int64)
    hashed = ((ids + 1) * 2654435761) % (1 << 24)
    rgb = np.stack([(hashed >> 16) & 255, (hashed >> 8) & 255, hashed & 255], axis=-1).astype(np.uint8)
    rgb[ids < 0] = 0
    return rgb


def instance_colours(labels: dict[int, str]) -> dict[str, list[int]]:
    """The legend of segmentation_image: "id:label" -> [r, g, b]."""
    ids = sorted(labels)
    colours = segmentation_image(np.array(ids, dtype=np.int64)).tolist()
    return {f"{i}:{labels[i]}": colour for i, colour in zip(ids, colours)}


def write_frame_images(frame: CameraFrame, out_dir: Path) -> dict[str, str]:
    """Write rgb.png, depth.png and segmentation.png; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"rgb": out_dir / "rgb.png", "depth": out_dir / "depth.png", "segmentation": out_dir / "segmentation.png"}
    Image.fromarray(frame.rgb).save(paths["rgb"])
    Image.fromarray(depth_image(frame.depth)).save(paths["depth"])
    Image.fromarray(segmentation_image(frame.segmentation)).save(paths["segmentation"])
    return {k: str(v) for k, v in paths.items()}
