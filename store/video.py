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
# On by default at 1 frame per simulated second. A frame costs ~1.5-2 ms of CPU in a trial on a CPU
# GL (llvmpipe; ~3 ms when the machine is loaded: sufia/sim/preview.py) and ~4.5 KB of JPEG, most of
# it mjr_render's per-geom work, not pixels, so the rate is the cost: a needle-lift trial (4.6 s
# simulated, ~0.43 s of wall time) gets 5-6 frames, ~2-3 % of its wall time and +25 KB, where 2 Hz
# cost 4-6 % (bench/video.py). --video-rate / sweep video_rate asks for more.
DEFAULT_VIDEO_RATE_HZ = 1.0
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
