"""Server-sent events of an OpenAI-compatible streamed chat completion, assembled into one answer.

Every server of the protocol (OpenAI, Ollama, vLLM, llama.cpp server) sends ``data: {json}``
lines, each a ``chat.completion.chunk`` whose ``choices[0].delta.content`` is the next piece of
text, the last with a ``finish_reason``; usage comes in a final chunk where the server sends it
(``stream_options.include_usage``); ``data: [DONE]`` ends the stream. Comment lines (``:``) and
other fields (``event:``, ``id:``) are ignored, as the SSE specification says.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from sufia.llm.base import LLMError
from sufia.records import TokenUsage

DONE = "[DONE]"


@dataclass
class AssembledStream:
    pieces: list[str] = field(default_factory=list)
    finish_reason: str | None = None
    usage: TokenUsage = field(default_factory=TokenUsage)
    model_id: str = ""
    fingerprint: str | None = None
    chunks: int = 0
    time_to_first_token_s: float | None = None
    last_chunk: dict[str, Any] | None = None
    done: bool = False

    @property
    def text(self) -> str:
        return "".join(self.pieces)

    def raw(self) -> dict[str, Any]:
        """What the recording keeps of the payload: the last chunk and how the stream went."""
        return {"stream": True, "chunks": self.chunks, "done": self.done, "last_chunk": self.last_chunk}


def read_stream(lines: Iterable[str], describe: str, started: float) -> AssembledStream:
    """Assemble the answer from the stream's lines; ``started`` is the perf_counter at the request."""
    assembled = AssembledStream()
    for line in lines:
        if not line.startswith("data:"):
            continue
        data = line[len("data:"):].strip()
        if data == DONE:
            assembled.done = True
            break
        try:
            chunk = json.loads(data)
        except json.JSONDecodeError:
            raise LLMError(f"{describe}: malformed stream chunk, not JSON: {data[:200]!r}", kind="malformed") from None
        if not isinstance(chunk, dict):
            raise LLMError(f"{describe}: malformed stream chunk: {data[:200]!r}", kind="malformed")
        if "error" in chunk:  # servers report failures mid-stream this way
            raise LLMError(f"{describe}: the server ended the stream with an error: {json.dumps(chunk['error'])[:300]}",
                           kind="malformed", cause="stream error")
        _add(assembled, chunk, started)
    if assembled.chunks == 0:
        raise LLMError(f"{describe}: the stream ended without any chunk", kind="malformed")
    return assembled


def _add(assembled: AssembledStream, chunk: dict[str, Any], started: float) -> None:
    assembled.chunks += 1
    assembled.last_chunk = chunk
    assembled.model_id = str(chunk.get("model") or assembled.model_id)
    assembled.fingerprint = chunk.get("system_fingerprint") or assembled.fingerprint
    usage = chunk.get("usage")
    if isinstance(usage, dict):
        assembled.usage = TokenUsage(prompt_tokens=int(usage.get("prompt_tokens") or 0),
                                     completion_tokens=int(usage.get("completion_tokens") or 0))
    choices = chunk.get("choices") or []
    if not choices or not isinstance(choices[0], dict):
        return  # e.g. the usage-only chunk
    choice = choices[0]
    delta = choice.get("delta") or {}
    content = delta.get("content") if isinstance(delta, dict) else None
    if isinstance(content, str) and content:
        if assembled.time_to_first_token_s is None:
            assembled.time_to_first_token_s = time.perf_counter() - started
        assembled.pieces.append(content)
    if choice.get("finish_reason"):
        assembled.finish_reason = choice["finish_reason"]
