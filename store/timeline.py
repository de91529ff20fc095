"""A trial's timeline: its story (LLM turns, code, API calls and results, events, camera frames,
outcome) as one ordered list, built here and only here.

``timeline(records)`` builds it from a trial file's records; ``timeline_from_index(rows)`` from the
index's rows when the file cannot be read. ``Store.timeline`` chooses between them; ``sufia trial
show`` and the audit review format the same entries.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from sufia.records import (
    ApiCall,
    ApiResult,
    CameraMeta,
    CodeBlock,
    Event,
    FrameRecord,
    JsonRecord,
    LLMRequest,
    LLMResponse,
    TrialOutcome,
)

SAFETY_EVENTS = frozenset({"verify_mismatch", "transfer_control", "error_limit", "perturbation", "interrupted",
                           "surgeon", "replan"})
"""Events a reviewer must see flagged."""

STORY_TYPES = (LLMRequest, LLMResponse, CodeBlock, ApiCall, ApiResult, Event, CameraMeta, TrialOutcome)


@dataclass(frozen=True)
class TimelineEntry:
    index: int
    kind: str
    """The record's kind (llm_request, llm_response, code, api_call, api_result, event, camera_meta for a
    frame, outcome); from the index: llm_call, api (a call with its result) and event."""
    sim_time_s: float
    wall_time_s: float
    safety: bool
    """A refusal, an error or a safety event: what a reviewer must not miss."""
    record: JsonRecord | None = None
    """The record (a frame's CameraMeta); None for an entry built from the index."""
    frame_recorded: bool | None = None
    """For frames: whether the images are in the file; None when the file was read without its sensors."""
    row: dict[str, Any] | None = None
    """The index row, for an entry built from the index."""

    def as_dict(self) -> dict[str, Any]:
        """The entry as JSON-ready data: the record's fields (or the index row's) with its kind."""
        data = self.record.model_dump(mode="json") if self.record is not None else dict(self.row or {})
        return {**data, "kind": self.kind}


def is_safety(record: JsonRecord) -> bool:
    if isinstance(record, LLMResponse):
        return record.error is not None
    if isinstance(record, CodeBlock):
        return not record.accepted or record.exception is not None
    if isinstance(record, ApiResult):
        return record.error is not None
    if isinstance(record, Event):
        return record.event in SAFETY_EVENTS
    return False


def timeline(records: Iterable[Any], sensors_read: bool = True) -> list[TimelineEntry]:
    """The story of a trial from its records (file order); a frame is one entry, whether its images
    were read (FrameRecord) or only its metadata (CameraMeta). ``sensors_read=False`` says the
    records were read without sensors, so whether a frame's images exist is not known."""
    records = list(records)
    framed = {r.meta.frame_index for r in records if isinstance(r, FrameRecord)}
    entries: list[TimelineEntry] = []
    for record in records:
        recorded: bool | None = isinstance(record, FrameRecord) or (None if not sensors_read else False)
        if isinstance(record, FrameRecord):
            record = record.meta
        elif not isinstance(record, STORY_TYPES) or (isinstance(record, CameraMeta) and record.frame_index in framed):
            continue
        entries.append(TimelineEntry(len(entries), record.kind, record.sim_time_s, record.wall_time_s,
                                     is_safety(record), record, frame_recorded=recorded))
    return entries


_INDEX_KINDS = (("llm_calls", "llm_call"), ("api_calls", "api"), ("events", "event"))


def timeline_from_index(rows: dict[str, list[dict[str, Any]]]) -> list[TimelineEntry]:
    """The story as the index holds it (one row per LLM call, API call and event), in sim-time order."""
    found = [(row.get("sim_time_s") or 0.0, order, kind, row)
             for order, (table, kind) in enumerate(_INDEX_KINDS) for row in rows.get(table, [])]
    found.sort(key=lambda item: (item[0], item[1]))
    return [TimelineEntry(i, kind, sim_time, row.get("wall_time_s") or 0.0,
                          bool(row.get("error")) or row.get("event") in SAFETY_EVENTS, row=row)
            for i, (sim_time, _, kind, row) in enumerate(found)]
