"""Opt-in response cache: an LLM request identical to one already in the store (same canonical
hash of model id, messages and parameters) is answered from the store and marked a cache hit,
so re-running a batch against an unchanged model costs no LLM calls."""

from __future__ import annotations

from collections.abc import Callable

from sufia.llm.base import LLMBackend, LLMReply, request_sha256
from sufia.records import ChatMessage, LLMResponse


class CachingBackend(LLMBackend):
    def __init__(self, inner: LLMBackend, lookup: Callable[[str], LLMResponse | None]):
        self.inner = inner
        self.info = inner.info
        self.lookup = lookup
        self.hits = 0

    def complete(self, messages: list[ChatMessage], parameters: dict) -> LLMReply:
        key = request_sha256(self.info.model_id, messages, parameters)
        cached = self.lookup(key)
        if cached is None or cached.error is not None:
            return self.inner.complete(messages, parameters)
        self.hits += 1
        return LLMReply.from_record(cached, attempts=0, cache_hit=True)


def store_lookup(store) -> Callable[[str], LLMResponse | None]:
    """Find a stored answer to a request: the index maps the request hash to (trial, call), and
    the response itself is read from that trial's file (the source of truth), sensors skipped."""
    from sqlalchemy import select

    from sufia.store.index import LLMCallRow, TrialRow
    from sufia.store.reader import read_trial_file

    def lookup(request_sha256: str) -> LLMResponse | None:
        query = (
            select(LLMCallRow.trial_id, LLMCallRow.call_index)
            .join(TrialRow, TrialRow.id == LLMCallRow.trial_id)
            .where(LLMCallRow.request_sha256 == request_sha256, LLMCallRow.error.is_(None),
                   LLMCallRow.response_chars.is_not(None), TrialRow.status == "complete")
            .order_by(LLMCallRow.trial_id)
            .limit(1)
        )
        with store.index.engine.connect() as conn:
            found = conn.execute(query).first()
        if found is None:
            return None
        trial = read_trial_file(store.trial_file(found.trial_id), sensors=False)
        return next((r for r in trial.records_of(LLMResponse) if r.call_index == found.call_index), None)

    return lookup
