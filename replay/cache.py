"""Opt-in response cache: an LLM request identical to one already in the store (same canonical
hash of model id, messages and parameters) is answered from the store and marked a cache hit,
so re-running a batch against an unchanged model costs no LLM calls."""

from __future__ import annotations

from typing import Callable

from sufia.llm.base import LLMBackend, LLMReply, request_sha256
from sufia.store.records import ChatMessage, LLMResponse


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
        return LLMReply(
            text=cached.text,
            finish_reason=cached.finish_reason,
            usage=cached.usage,
            latency_s=0.0,
            model_id=cached.model_id,
            fingerprint=cached.fingerprint,
            attempts=0,
            raw=cached.raw or {},
            cache_hit=True,
        )
