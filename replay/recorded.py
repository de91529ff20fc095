"""The `recorded` model: serves a trial's recorded LLM responses, in order, for exact replay.

Before answering call i it compares the request it was sent with recorded request i (canonical
hash of model id, messages and parameters). A different request is the divergence: the replay
stops being exact there, and the difference is kept for the report.

Each purpose has its own sequence: the planner's calls are 0, 1, ...; the scene-context calls
(``--scene-context``) -1, -2, ... A model serves the records of one purpose only, so a recording
with a scene description pairs the planner's answers exactly as one without it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

from sufia.llm.base import LLMBackend, LLMError, LLMReply, error_from_record, request_sha256
from sufia.records import ChatMessage, LLMPurpose, LLMRequest, LLMResponse, ModelInfo


@dataclass(frozen=True)
class RequestDivergence:
    call_index: int
    message_index: int | None
    recorded: str
    replayed: str
    stream: str = "llm_request"
    field: str = "messages"


class RecordedModel(LLMBackend):
    takes_images = True  # a recorded scene-context call is served like any other

    def __init__(
        self,
        original: ModelInfo,
        requests: list[LLMRequest],
        responses: list[LLMResponse],
        on_divergence=None,
        purpose: LLMPurpose = "planner",
    ):
        self.info = ModelInfo(
            name="recorded",
            provider="recorded",
            model_id=original.model_id,
            base_url=original.base_url,
            fingerprint=original.fingerprint,
            scripted=original.scripted,
        )
        self.purpose = purpose
        self.requests = {r.call_index: r for r in requests if r.purpose == purpose}
        self.responses = {r.call_index: r for r in responses if r.purpose == purpose}
        self.calls = 0
        self.divergence: RequestDivergence | None = None
        self.on_divergence = on_divergence

    def complete(self, messages: list[ChatMessage], parameters: dict) -> LLMReply:
        return self._serve(messages, parameters, ())

    def complete_with_image(self, messages: list[ChatMessage], parameters: dict, image_png: bytes) -> LLMReply:
        return self._serve(messages, parameters, (hashlib.sha256(image_png).hexdigest(),))

    def _serve(self, messages: list[ChatMessage], parameters: dict, image_sha256s: tuple[str, ...]) -> LLMReply:
        index = self.calls if self.purpose == "planner" else -(self.calls + 1)
        self.calls += 1
        recorded_request = self.requests.get(index)
        if recorded_request is None or index not in self.responses:
            what = "LLM response" if self.purpose == "planner" else f"{self.purpose} response"
            raise LLMError(
                f"the recording has no {what} #{index}: the replayed trial asked more than the original",
                kind="config", cause="recording exhausted",
            )
        replayed_hash = request_sha256(self.info.model_id, messages, parameters, image_sha256s)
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
