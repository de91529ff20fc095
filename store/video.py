"""The endoscope video stream: sensor_msgs/CompressedImage frames at a steady sim-time rate.

A viewer channel (the reader skips it; perception-query frames stay raw and exact on their own
topics). Frames are the endoscope's RGB rendered at VIDEO_SIZE and JPEG-encoded by Pillow with
fixed settings (no EXIF, no optimisation passes), so the same pixels give the same bytes.
numpy and Pillow are imported by the encoder, so the CLI can read the defaults without them.
"""

from __future__ import annotations

import io
import struct
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

VIDEO_TOPIC = "/camera/video/compressed"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
# On by default at 2 frames per simulated second: a frame is drawn in the perception renderer's GL
# context (sufia/sim/preview.py) for ~5 ms on a CPU GL and ~4.5 KB of JPEG, so a needle-lift trial
# (4.6 s simulated) gets 10 frames, ~3-5 % of its wall time and +45 KB (bench/video.py).
DEFAULT_VIDEO_RATE_HZ = 2.0
VIDEO_SIZE = 256  # pixels a side
JPEG_QUALITY = 80
_CDR_LE_HEADER = b"\x00\x01\x00\x00"  # store/cdr_pack.py's, without importing numpy


def encode_jpeg(rgb: np.ndarray) -> bytes:
    import numpy as np
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(
        out, format="JPEG", quality=JPEG_QUALITY, optimize=False, progressive=False, subsampling=2)
    return out.getvalue()


def compressed_image(log_time_ns: int, frame_id: str, fmt: str, data: bytes) -> bytes:
    """CDR of sensor_msgs/CompressedImage (header, format, uint8[] data); byte-equal to rosbags (tested)."""
    parts = [_CDR_LE_HEADER, struct.pack("<iI", log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000)]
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
