"""The recorded endoscope video, written again by an exact replay while it is identical.

A video frame is viewer data (never compared) rendered from the scene's state, and the same state
gives the same JPEG bytes (sufia/video.py, tested across processes). So while the replay's records
are the recorded ones bit for bit, frame k of the replay is recorded frame k: the replay writes it
from the recording instead of rendering and encoding it again (about 5 % of a trial's CPU). From the
first divergence on, and for any frame the recording does not hold at that time and camera, the
replay renders its own.
"""

from __future__ import annotations

from typing import Any

from sufia.records import sim_time_ns
from sufia.store.codecs import TYPESTORE
from sufia.store.ros_channels import optical_frame
from sufia.store.video import COMPRESSED_IMAGE

JPEG = "jpeg"


class RecordedVideo:
    """VideoTap's ``recorded`` source: recorded frame ``index`` as JPEG bytes, or None to render it."""

    def __init__(self, messages: list[tuple[int, bytes]], epoch_ns: int, comparator: Any):
        """``messages``: the recording's video messages (log time, CDR); ``comparator``: the replay's
        ReplayComparator (its ``divergence`` says whether the replay is still identical)."""
        self.messages = messages
        self.epoch_ns = epoch_ns
        self.comparator = comparator
        self.served = 0

    def __call__(self, index: int, sim_time_s: float, camera: str) -> bytes | None:
        if self.comparator.divergence is not None or index >= len(self.messages):
            return None
        log_time, data = self.messages[index]
        if log_time != self.epoch_ns + sim_time_ns(sim_time_s):  # another moment (or a clamped stamp): render it
            return None
        try:
            message: Any = TYPESTORE.deserialize_cdr(data, COMPRESSED_IMAGE)
        except Exception:  # noqa: BLE001 - not a frame this replay can serve: it renders its own
            return None
        stamp = message.header.stamp
        if (message.format != JPEG or message.header.frame_id != optical_frame(camera)
                or stamp.sec * 1_000_000_000 + stamp.nanosec != log_time):
            return None
        self.served += 1
        return bytes(message.data)
