"""The endoscope video stream: sensor_msgs/CompressedImage frames at a steady sim-time rate.

A viewer channel (the reader skips it; perception-query frames stay raw and exact on their own
topics). Frames are the endoscope's RGB rendered at VIDEO_SIZE and JPEG-encoded with fixed settings
(baseline, 4:2:0, no optimisation passes, no EXIF), so the same pixels give the same bytes.
OpenCV is imported by the encoder, so the CLI can read the defaults without it.
"""

from __future__ import annotations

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
    """JPEG of an RGB uint8 image, by OpenCV's libjpeg-turbo: the same bytes as Pillow's save(format="JPEG",
    quality=JPEG_QUALITY, optimize=False, progressive=False, subsampling=2), which encoded frames before
    (all 376 frames of 12 trials compared, and tests/test_foxglove_channels.py), for ~0.3 ms of CPU a
    frame in a trial instead of ~0.5 (Pillow adds Python set-up and a copy into its own image storage)."""
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY, cv2.IMWRITE_JPEG_PROGRESSIVE, 0, cv2.IMWRITE_JPEG_OPTIMIZE, 0,
              cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]  # OpenCV's defaults, stated
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"OpenCV could not encode an image of shape {rgb.shape} and dtype {rgb.dtype} as JPEG")
    return jpeg.tobytes()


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
