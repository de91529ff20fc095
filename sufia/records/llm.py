"""The records of the conversation with the LLM: each request as sent and each response as received."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from .base import JsonRecord


class ChatMessage(BaseModel):
    """One message of the conversation."""

    model_config = ConfigDict(extra="forbid")

    role: Literal["system", "user", "assistant"] = Field(description="Who speaks.")
    content: str = Field(description="The message text exactly as sent or received.")


class TokenUsage(BaseModel):
    """Tokens the provider counted for one call."""

    model_config = ConfigDict(extra="forbid")

    prompt_tokens: int = Field(0, description="Tokens of the request.")
    completion_tokens: int = Field(0, description="Tokens of the answer.")


LLMPurpose = Literal["planner", "scene_context"]
"""What a call is for: the planner's conversation (calls 0, 1, ...) or the scene description a
vision model gives before planning (``--scene-context``; calls -1, -2, ..., so that the planner's
numbering, which exact replay pairs responses by, is the same with or without it)."""


class ImageReference(BaseModel):
    """An image sent with a request, named by the recorded camera frame it was encoded from
    (the bytes are not repeated in the request record)."""

    model_config = ConfigDict(extra="forbid")

    frame_index: int = Field(description="CameraMeta.frame_index of the recorded frame whose RGB image was sent.")
    media_type: str = Field("image/png", description="How the image was encoded in the request's data URL.")
    sha256: str = Field(description="sha256 of the encoded image bytes as sent.")


class LLMRequest(JsonRecord):
    """One request to the LLM, with the whole conversation so far."""

    kind: Literal["llm_request"] = Field("llm_request", description="Record kind tag.")
    call_index: int = Field(description="Index of the LLM call over the trial, from 0.")
    model_id: str = Field(description="The model id sent to the provider.")
    messages: list[ChatMessage] = Field(description="The conversation as sent.")
    parameters: dict[str, Any] = Field(default_factory=dict, description="Sampling parameters as sent (temperature, seed, ...).")
    request_sha256: str = Field(description="Canonical hash of model id, messages and parameters (and images, if any).")
    purpose: LLMPurpose = Field("planner", description="The planner's conversation, or the scene-context description.")
    images: list[ImageReference] = Field(
        default_factory=list, description="Images sent with the last user message, by recorded frame.")


class LLMResponse(JsonRecord):
    """The answer to one request (or why there was none)."""

    kind: Literal["llm_response"] = Field("llm_response", description="Record kind tag.")
    call_index: int = Field(description="The LLMRequest this answers.")
    purpose: LLMPurpose = Field("planner", description="Purpose of the request this answers.")
    text: str = Field(description="The assistant's answer text.")
    finish_reason: str | None = Field(None, description="Provider's finish reason ('stop', 'length', ...).")
    usage: TokenUsage = Field(default_factory=TokenUsage, description="Token counts reported by the provider.")
    latency_s: float = Field(0.0, description="Wall-clock seconds the call took (host measurement, not compared in replay).")
    model_id: str = Field("", description="Model id the provider says answered.")
    fingerprint: str | None = Field(None, description="Server-reported system fingerprint, where given.")
    attempts: int = Field(1, description="HTTP attempts including retries.")
    cache_hit: bool = Field(False, description="True when the answer came from the response cache.")
    error: str | None = Field(None, description="Set when no usable answer came back (timeout, HTTP error).")
    raw: dict[str, Any] | None = Field(None, description="Provider payload as received.")
    stream_chunks: int | None = Field(None, description="Streamed answers: SSE chunks received.")
    time_to_first_token_s: float | None = Field(None, description="Streamed answers: seconds to the first text.")
