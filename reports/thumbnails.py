"""Frame thumbnails of failed trials, read from the recorded camera frames."""

from __future__ import annotations

import base64
import io

import numpy as np
from PIL import Image

from sufia.records import FrameRecord
from sufia.store.reader import TrialFile

THUMBNAIL_SIZE = (192, 192)


def png_data_uri(rgb: np.ndarray, size: tuple[int, int] | None = THUMBNAIL_SIZE) -> str:
    image = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), mode="RGB")
    if size is not None:
        image.thumbnail(size)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG", optimize=False)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode()


def last_frame(trial: TrialFile) -> FrameRecord | None:
    """The last frame of a trial: what the camera saw when it ended (None when none was recorded)."""
    frames = trial.records_of(FrameRecord)
    return frames[-1] if frames else None
