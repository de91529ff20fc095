"""The records of running the LLM's code: code blocks, the API calls they make and their results,
and the events (safety, operator, simulator) of the trial."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from .base import JsonRecord


class CodeBlock(JsonRecord):
    """One Python block taken from an answer, and what running it printed."""

    kind: Literal["code"] = Field("code", description="Record kind tag.")
    call_index: int = Field(description="The LLM call whose answer held the block.")
    block_index: int = Field(description="Index of the block over the whole trial.")
    code: str = Field(description="The block's source as extracted from the answer.")
    accepted: bool = Field(description="False when the sandbox refused to run it.")
    rejection: str | None = Field(None, description="Why the sandbox refused it.")
    stdout: str = Field("", description="What the block printed.")
    exception: str | None = Field(None, description="Traceback text sent back to the LLM.")
    duration_s: float = Field(0.0, description="Wall-clock seconds the block ran (host measurement).")


class ApiCall(JsonRecord):
    """A call of the robot/perception API made by the LLM's code, as asked."""

    kind: Literal["api_call"] = Field("api_call", description="Record kind tag.")
    call_id: int = Field(description="Index of the call over the trial, from 0; its ApiResult and frames carry it.")
    block_index: int = Field(description="The CodeBlock that made the call.")
    function: str = Field(description="API function name, e.g. 'detect_object'.")
    arguments: dict[str, Any] = Field(description="Arguments by parameter name, as JSON.")


class ApiResult(JsonRecord):
    """What an API call returned and printed."""

    kind: Literal["api_result"] = Field("api_result", description="Record kind tag.")
    call_id: int = Field(description="The ApiCall this answers.")
    function: str = Field(description="API function name.")
    result: Any = Field(None, description="Returned value, as JSON.")
    printed: str = Field("", description="Text the call printed (what the LLM sees).")
    error: str | None = Field(None, description="Error text when the call failed or was refused.")


EventType = Literal[
    "verify_ok",
    "verify_mismatch",
    "replan",
    "transfer_control",
    "error",
    "error_limit",
    "perturbation",
    "grasp",
    "release",
    "surgeon",
    "interrupted",
    "infrastructure_error",
    "note",
]


class Event(JsonRecord):
    """A safety, operator or simulator event."""

    kind: Literal["event"] = Field("event", description="Record kind tag.")
    event: EventType = Field(description="What happened.")
    message: str = Field(description="One line for people.")
    detail: dict[str, Any] = Field(default_factory=dict, description="Event-specific values, as JSON.")
