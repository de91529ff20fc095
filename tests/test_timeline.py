"""One timeline of a trial, built in sufia.store.timeline, behind `sufia trial show`, the audit
review and Store.timeline; from the index's rows when the file cannot be read."""

from __future__ import annotations

import pytest

from sufia.records import ApiCall, CameraMeta, FrameRecord, SimCheckpoint, TrialHeader
from sufia.reports.audit import build_timeline
from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial
from sufia.store.timeline import timeline

STORY = {"llm_request", "llm_response", "code", "api_call", "api_result", "event", "camera_meta", "outcome"}


@pytest.fixture()
def recorded(tmp_path):
    with Store.open(tmp_path / "store", create=True) as store:
        summary, emitted = record_trial(store, "story", StreamConfig(duration_s=2.0, frame_rate_hz=1.0))
        yield store, summary, emitted


def test_the_timeline_is_the_story_records_in_file_order(recorded):
    store, summary, _ = recorded
    trial = store.read_trial(summary.id)
    entries = timeline(trial.records)
    story = [r.meta if isinstance(r, FrameRecord) else r for r in trial.records
             if not isinstance(r, (TrialHeader, SimCheckpoint)) and getattr(r, "kind", "") in STORY | {"camera_frame"}]
    assert [e.record for e in entries] == story and [e.index for e in entries] == list(range(len(story)))
    assert {e.kind for e in entries} == STORY
    frames = [e for e in entries if e.kind == "camera_meta"]
    assert frames and all(e.frame_recorded for e in frames)
    assert not any(e.safety for e in entries)  # verify_ok, grasp, no errors


def test_refusals_errors_and_safety_events_are_flagged():
    from sufia.records import ApiResult, CodeBlock, Event, LLMResponse

    records = [
        CodeBlock(call_index=0, block_index=0, code="import os", accepted=False, rejection="import of os"),
        CodeBlock(call_index=0, block_index=1, code="x = 1", accepted=True),
        ApiResult(call_id=0, function="detect_object", error="ValueError: no such object 'kidney'"),
        ApiResult(call_id=1, function="open_gripper"),
        Event(event="verify_mismatch", message="needle not where expected"),
        Event(event="grasp", message="PSM1 grasped needle"),
        LLMResponse(call_index=1, text="", error="timeout after 60 s"),
    ]
    assert [e.safety for e in timeline(records)] == [True, False, True, False, True, False, True]


def test_store_cli_and_audit_share_it(recorded):
    store, summary, _ = recorded
    from_store, problem = store.timeline(summary.id)
    full = timeline(store.read_trial(summary.id).records)
    assert problem is None
    assert [(e.kind, e.record) for e in from_store] == [(e.kind, e.record) for e in full]
    assert all(e.frame_recorded is None for e in from_store if e.kind == "camera_meta")  # read without sensors
    review = build_timeline(store.read_trial(summary.id).records)
    assert [(r.index, r.sim_time_s) for r in review] == [(e.index, e.sim_time_s) for e in full]
    assert [r.kind for r in review if r.kind == "api_call"] == ["api_call"] * len(store.read_trial(summary.id).records_of(ApiCall))


def test_an_unreadable_file_gives_the_timeline_the_index_holds(recorded):
    store, summary, emitted = recorded
    path = store.path / summary.file
    data = bytearray(path.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = bytes(64)  # damage inside a compressed chunk
    path.write_bytes(bytes(data))
    entries, problem = store.timeline(summary.id)
    assert "story.mcap" in problem
    calls = [r for r in emitted if isinstance(r, ApiCall)]
    assert [e.row["call_id"] for e in entries if e.kind == "api"] == [c.call_id for c in calls]
    assert {e.kind for e in entries} == {"llm_call", "api", "event"}
    times = [e.sim_time_s for e in entries]
    assert times == sorted(times) and all(e.record is None for e in entries)
    assert all(not isinstance(e.record, CameraMeta) for e in entries)
