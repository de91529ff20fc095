"""The `recorded` model: serves a trial's recorded LLM responses, in order, for exact replay.

Before answering call i it compares the request it was sent with recorded request i (canonical
hash of model id, messages and parameters). A different request is the divergence: the replay
stops being exact there, and the difference is kept for the report.
"""

from __future__ import annotations

from dataclasses import dataclass

from sufia.llm.base import LLMBackend, LLMError, LLMReply, error_from_record, request_sha256
from sufia.records import ChatMessage, LLMRequest, LLMResponse, ModelInfo


@dataclass(frozen=True)
class RequestDivergence:
    call_index: int
    message_index: int | None
    recorded: str
    replayed: str
    stream: str = "llm_request"
    field: str = "messages"


class RecordedModel(LLMBackend):
    def __init__(
        self,
        original: ModelInfo,
        requests: list[LLMRequest],
        responses: list[LLMResponse],
        on_divergence=None,
    ):
        self.info = ModelInfo(
            name="recorded",
            provider="recorded",
            model_id=original.model_id,
            base_url=original.base_url,
            fingerprint=original.fingerprint,
            scripted=original.scripted,
        )
        self.requests = {r.call_index: r for r in requests}
        self.responses = {r.call_index: r for r in responses}
        self.calls = 0
        self.divergence: RequestDivergence | None = None
        self.on_divergence = on_divergence

    def complete(self, messages: list[ChatMessage], parameters: dict) -> LLMReply:
        index = self.calls
        self.calls += 1
        recorded_request = self.requests.get(index)
        if recorded_request is None or index not in self.responses:
            raise LLMError(
                f"the recording has no LLM response #{index}: the replayed trial asked more than the original",
                kind="config", cause="recording exhausted",
            )
        replayed_hash = request_sha256(self.info.model_id, messages, parameters)
        if replayed_hash != recorded_request.request_sha256 and self.divergence is None:
            self._diverged(_first_difference(index, recorded_request.messages, messages))
        response = self.responses[index]
        self._check_consistent(index, response)
        if response.error is not None:
            raise error_from_record(response)
        return LLMReply.from_record(response)


    def _check_consistent(self, index: int, response: LLMResponse) -> None:
        """The next recorded request repeats this response as its assistant message; an edited
        response (or request) shows up as a disagreement between the two, at this record."""
        this_request, next_request = self.requests.get(index), self.requests.get(index + 1)
        if self.divergence is not None or this_request is None or next_request is None:
            return
        position = len(this_request.messages)
        if position >= len(next_request.messages):
            return
        echoed = next_request.messages[position]
        if echoed.role == "assistant" and echoed.content != response.text:
            self._diverged(RequestDivergence(index, None, echoed.content, response.text, stream="llm_response", field="text"))

    def _diverged(self, divergence: RequestDivergence) -> None:
        self.divergence = divergence
        if self.on_divergence is not None:
            self.on_divergence(divergence)


def _first_difference(call_index: int, recorded: list[ChatMessage], replayed: list[ChatMessage]) -> RequestDivergence:
    for i, (a, b) in enumerate(zip(recorded, replayed)):
        if a != b:
            return RequestDivergence(call_index, i, f"{a.role}: {a.content}", f"{b.role}: {b.content}")
    if len(recorded) != len(replayed):
        return RequestDivergence(call_index, min(len(recorded), len(replayed)), f"{len(recorded)} messages", f"{len(replayed)} messages")
    return RequestDivergence(call_index, None, "parameters or model id", "parameters or model id")
