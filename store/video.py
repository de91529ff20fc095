"""The endoscope video stream: sensor_msgs/CompressedImage frames at a steady sim-time rate.

A viewer channel (the reader skips it; perception-query frames stay raw and exact on their own
topics). Frames are the endoscope's RGB rendered at VIDEO_SIZE and JPEG-encoded by Pillow with
fixed settings (no EXIF, no optimisation passes), so the same pixels give the same bytes.
"""

from __future__ import annotations

import io
import struct

import numpy as np
from PIL import Image

from sufia.store.cdr_pack import CDR_LE_HEADER

VIDEO_TOPIC = "/camera/video/compressed"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
# Off by default: on a CPU GL a trial's first frame costs ~130 ms (a GL context) and each further one
# ~10-20 ms, ~15 % of a needle-lift trial at 2 Hz, past bench/record.py's 1.10 budget. `--video-rate 2`.
DEFAULT_VIDEO_RATE_HZ = 0.0
VIDEO_SIZE = 256  # pixels a side; rendering on a CPU GL costs ~size^2
JPEG_QUALITY = 80


def encode_jpeg(rgb: np.ndarray) -> bytes:
    out = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(
        out, format="JPEG", quality=JPEG_QUALITY, optimize=False, progressive=False, subsampling=2)
    return out.getvalue()


def compressed_image(log_time_ns: int, frame_id: str, fmt: str, data: bytes) -> bytes:
    """CDR of sensor_msgs/CompressedImage (header, format, uint8[] data); byte-equal to rosbags (tested)."""
    parts = [CDR_LE_HEADER, struct.pack("<iI", log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000)]
    size = 8
    for text in (frame_id, fmt):
        encoded = text.encode() + b"\0"
        pad = -size % 4
        parts.append(b"\0" * pad + struct.pack("<I", len(encoded)) + encoded)
        size += pad + 4 + len(encoded)
    pad = -size % 4
    parts.append(b"\0" * pad + struct.pack("<I", len(data)))
    parts.append(data)
    return b"".join(parts)
