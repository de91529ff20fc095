"""Offline perception replay: run a perception module on a trial's recorded frames, no simulation.

For every perception query recorded in the trial (the frame detect_object or verify_object
took), the new module's detections are compared with what was recorded (the text the LLM saw)
and with the recorded ground truth (/tf poses at that sim time).

A frame is paired with the printed text of the API call that took it, by call id: the frame's
CameraMeta.call_id, or in files of format 1 (which did not record it) the ApiCall the frame
follows in the file, since a frame is taken inside its call. A call refused before it rendered
therefore takes no other call's frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sufia.errors import UsageError
from sufia.perception.detections_text import parse_observed_positions
from sufia.records import ApiCall, ApiResult, FrameRecord, ObjectPoses, Record


@dataclass
class QueryComparison:
    frame_index: int
    call_id: int | None  # the API call that took the frame, whose printed text is "recorded"
    sim_time_s: float
    query: str
    recorded: list[list[float]]
    replayed: list[list[float]]
    ground_truth: list[float] | None
    recorded_error_m: float | None
    replayed_error_m: float | None
    shift_m: float | None  # nearest replayed detection vs nearest recorded detection

    def as_dict(self) -> dict[str, Any]:
        return dict(vars(self))


@dataclass
class OfflineReport:
    trial_id: str
    perception: str
    recorded_perception: str
    queries: list[QueryComparison] = field(default_factory=list)
    frames_per_second: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        errors = [q.replayed_error_m for q in self.queries if q.replayed_error_m is not None]
        return {
            "trial_id": self.trial_id,
            "perception": self.perception,
            "recorded_perception": self.recorded_perception,
            "queries": [q.as_dict() for q in self.queries],
            "found": sum(1 for q in self.queries if q.replayed),
            "not_found": sum(1 for q in self.queries if not q.replayed),
            "median_error_m": float(np.median(errors)) if errors else None,
            "frames_per_second": self.frames_per_second,
        }


def _nearest(points: list[np.ndarray], target: np.ndarray | None) -> float | None:
    if target is None or not points:
        return None
    return float(min(np.linalg.norm(p - target) for p in points))


def offline_perception_replay(store, trial_id: str, perception: str) -> OfflineReport:
    from sufia.perception.base import get_perception

    module = get_perception(perception)
    trial = store.read_trial(trial_id)
    frames = perception_frames(trial.records)
    if not frames:
        raise UsageError(f"trial {trial_id} has no recorded perception frames to replay")
    poses = trial.records_of(ObjectPoses)
    printed = {r.call_id: r.printed for r in trial.records_of(ApiResult)}
    report = OfflineReport(trial_id=trial_id, perception=perception, recorded_perception=trial.header.perception)
    started = time.perf_counter()
    for call_id, record in frames:
        query = record.meta.query or ""
        detections = module.detect(record.frame, query)
        replayed = [d.position for d in detections]
        recorded_text = printed.get(call_id, "") if call_id is not None else ""
        recorded = parse_observed_positions(recorded_text, query)
        truth = _ground_truth(poses, query, record.frame.sim_time_s)
        shift = None
        if replayed and recorded:
            shift = float(min(np.linalg.norm(a - b) for a in replayed for b in recorded))
        report.queries.append(
            QueryComparison(
                frame_index=record.meta.frame_index,
                call_id=call_id,
                sim_time_s=record.frame.sim_time_s,
                query=query,
                recorded=[p.tolist() for p in recorded],
                replayed=[p.tolist() for p in replayed],
                ground_truth=None if truth is None else truth.tolist(),
                recorded_error_m=_nearest(recorded, truth),
                replayed_error_m=_nearest(replayed, truth),
                shift_m=shift,
            )
        )
    elapsed = time.perf_counter() - started
    report.frames_per_second = len(frames) / elapsed if elapsed > 0 else float("inf")
    return report


def perception_frames(records: list[Record]) -> list[tuple[int | None, FrameRecord]]:
    """Each perception frame with the call_id of the API call that took it (see the module's docstring)."""
    frames: list[tuple[int | None, FrameRecord]] = []
    last_call: int | None = None
    for record in records:
        if isinstance(record, ApiCall):
            last_call = record.call_id
        elif isinstance(record, ApiResult):
            last_call = None  # a frame after its call's result belongs to no call
        elif isinstance(record, FrameRecord) and record.meta.reason == "perception":
            frames.append((record.meta.call_id if record.meta.call_id is not None else last_call, record))
    return frames


def _ground_truth(poses: list[ObjectPoses], name: str, sim_time: float) -> np.ndarray | None:
    """Ground-truth position of the object at the pose sample nearest in time to the frame."""
    candidates = [p for p in poses if name in p.poses]
    if not candidates:
        return None
    nearest = min(candidates, key=lambda p: abs(p.sim_time_s - sim_time))
    return np.asarray(nearest.poses[name][0], dtype=float)


def screen_perception(store, trial_ids: list[str], perception: str) -> list[dict[str, Any]]:
    """Offline replay of ``perception`` over the trials, summed per needle variant and object queried:
    frames, the share where the object was found, the median box-centre error against ground truth,
    and the same median for the modules the frames were recorded with."""
    groups: dict[tuple[str, str], list[tuple[QueryComparison, str]]] = {}
    for trial_id in trial_ids:
        variant = store.get(trial_id).variant or "-"
        try:
            report = offline_perception_replay(store, trial_id, perception)
        except UsageError as exc:
            if "no recorded perception frames" in str(exc):
                continue
            raise
        for query in report.queries:
            groups.setdefault((variant, query.query), []).append((query, report.recorded_perception))
    rows = []
    for (variant, query_name), queries in sorted(groups.items()):
        errors = [q.replayed_error_m for q, _ in queries if q.replayed_error_m is not None]
        recorded_errors = [q.recorded_error_m for q, _ in queries if q.recorded_error_m is not None]
        rows.append({
            "variant": variant, "object": query_name, "frames": len(queries),
            "found": sum(1 for q, _ in queries if q.replayed),
            "found_rate": sum(1 for q, _ in queries if q.replayed) / len(queries),
            "median_error_m": float(np.median(errors)) if errors else None,
            "recorded_modules": sorted({module for _, module in queries}),
            "recorded_median_error_m": float(np.median(recorded_errors)) if recorded_errors else None,
        })
    return rows
