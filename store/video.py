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
DEFAULT_VIDEO_RATE_HZ = 2.0  # the default keeps bench/record.py's recording overhead within its budget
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
