"""Shared helpers for tests that run whole trials: a store, a loopback "LLM" that answers with the
reference policy over the real chat-completions protocol, and a trial-file rewriter."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sufia.llm.base import RetryPolicy
from sufia.planner.reference import ReferencePlanner
from sufia.records import ChatMessage, LLMResponse, TrialHeader, TrialOutcome
from sufia.store.store import Store

FAST_RETRY = RetryPolicy(max_attempts=2, initial_backoff_s=0.01, max_backoff_s=0.05, timeout_s=5.0)


def reference_answer(body: Any, task: str = "needle_lift") -> str:
    """What the reference policy of ``task`` answers to a chat-completions request body."""
    messages = [ChatMessage(role=m["role"], content=m["content"]) for m in body["messages"]]
    return ReferencePlanner(task=task).answer(messages)


def rewrite_trial(store: Store, trial_id: str, edit: Callable[[int, Any], Any], scene_edit=None, drop: tuple[str, ...] = (),
                  versions: dict[str, str] | None = None) -> str:
    """Copy a recorded trial into a new trial file, passing every record through ``edit(index,
    record)`` (return the record, a changed copy, or None to drop it) and the attached scene
    through ``scene_edit(bytes) -> bytes``, leaving out the attachments named in ``drop``, with the
    header's ``versions`` updated from ``versions``.
    Returns the new id."""
    trial = store.read_trial(trial_id)
    new_id = store.new_trial_id()
    attachments = {name: data for name, data in trial.attachments.items() if name not in drop}
    header: TrialHeader = trial.header.model_copy(update={"trial_id": new_id})
    if versions is not None:  # as if recorded with other software or on another machine
        header = header.model_copy(update={"versions": {**header.versions, **versions}})
    if scene_edit is not None:
        attachments["scene.xml"] = scene_edit(attachments["scene.xml"])
        header = header.model_copy(update={"scene_sha256": hashlib.sha256(attachments["scene.xml"]).hexdigest()})
    outcome: TrialOutcome | None = None
    with store.recorder(header, attachments) as recorder:
        for index, record in enumerate(trial.records):
            if isinstance(record, TrialHeader):
                continue
            if isinstance(record, TrialOutcome):
                outcome = record
                continue
            changed = edit(index, record)
            if changed is not None:
                recorder.emit(changed)
        recorder.finish(outcome)
    return new_id


def edit_response(call_index: int, new_text: str) -> Callable[[int, Any], Any]:
    def edit(_index: int, record: Any) -> Any:
        if isinstance(record, LLMResponse) and record.call_index == call_index:
            return record.model_copy(update={"text": new_text})
        return record

    return edit


def open_store(tmp_path: Path) -> Store:
    return Store.open(tmp_path / "store", create=True)
