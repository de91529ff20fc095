"""VideoTap: records the endoscope video stream (store/video.py) beside a trial's records.

It sits in front of the trial's sink: every record passes through unchanged, and after each
ObjectPoses (the last record of a state emission) or checkpoint (the trial's first record, at
t = 0) at or past the next frame time k / rate, it renders a small endoscope RGB image (in the
perception renderer's GL context: sufia/sim/preview.py) and hands the JPEG to the recorder. The
frames never enter the record stream, so replay (which compares records) and the sinks behind the
tee never see them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sufia.records import ObjectPoses, SimCheckpoint
from sufia.store.video import VIDEO_SIZE, encode_jpeg


class VideoTap:
    def __init__(self, sink: Any, recorder: Any, workspace: Any, rate_hz: float,
                 recorded: Callable[[int, float, str], bytes | None] | None = None):
        """``recorded(index, sim_time_s, camera)``: the JPEG of frame ``index`` as it was recorded, to write
        instead of rendering it, or None to render it (an exact replay: replay/recorded_video.py)."""
        self.sink, self.recorder, self.workspace = sink, recorder, workspace
        self.period_s = 1.0 / rate_hz
        self.frames = 0
        self.recorded = recorded

    def emit(self, record: Any) -> None:
        self.sink.emit(record)
        # half a state period of slack: frame k is the first state at or after k / rate
        if isinstance(record, (ObjectPoses, SimCheckpoint)) and record.sim_time_s + 1e-6 >= self.frames * self.period_s:
            self.write_frame(record.sim_time_s)

    def write_frame(self, sim_time_s: float) -> None:
        camera = self.workspace.camera.camera
        jpeg = self.recorded(self.frames, sim_time_s, camera) if self.recorded is not None else None
        if jpeg is None:
            jpeg = encode_jpeg(self.workspace.render_preview(VIDEO_SIZE))
        self.recorder.write_video_frame(sim_time_s, camera, "jpeg", jpeg)
        self.frames += 1
