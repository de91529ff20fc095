"""The interface every model speaks, its reply, its error, and the retry policy.

Failure semantics (the planner loop relies on them):

* :class:`LLMError` means no usable reply came back from the provider: timeouts, connection
  failures, 429 and 5xx after the retries are spent, any other HTTP error status at once (401,
  404: retrying does not help), a refused connection, a DNS or TLS failure at once (they do not
  pass by waiting), and a malformed payload (not JSON, no ``choices``, no message: a protocol
  mismatch). Its ``kind`` is ``"timeout"``, ``"connection"``, ``"http_status"``, ``"malformed"``
  or ``"config"``; its ``cause`` is a short phrase for reports ("connection refused", "HTTP 401",
  "timeout"...). The planner loop ends the trial with the infrastructure outcome ``error`` on
  any LLMError: the endpoint failed, not the model.
* A well-formed reply whose text is empty (``content`` null or ``""``, e.g. a content filter or
  ``finish_reason == "length"`` before any text) is returned as an :class:`LLMReply` with
  ``text == ""``; the loop tells the model its answer was empty and counts it as one of the
  trial's errors, exactly like an answer without code.
"""

from __future__ import annotations

import hashlib
import socket
import ssl
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal, TypeVar

from sufia.errors import SufiaError
from sufia.records import ChatMessage, ImageReference, LLMPurpose, LLMRequest, LLMResponse, ModelInfo, TokenUsage
from sufia.records.canonical import canonical_bytes

# Set explicitly on every request (and therefore recorded) unless the registry or caller says otherwise.
DEFAULT_PARAMETERS: dict[str, Any] = {"temperature": 0.0, "seed": 0, "max_tokens": 2048}

ErrorKind = Literal["timeout", "connection", "http_status", "malformed", "config"]


class LLMError(SufiaError):
    """No usable reply from the model provider; the message says why and after how many attempts."""

    def __init__(self, message: str, *, kind: ErrorKind, attempts: int = 1, status: int | None = None,
                 cause: str | None = None):
        self.kind, self.attempts, self.status = kind, attempts, status
        self.cause = cause or default_cause(kind, status)
        super().__init__(message)

    def to_record(self, call_index: int, *, model_id: str = "", sim_time_s: float = 0.0,
                  wall_time_s: float = 0.0, purpose: LLMPurpose = "planner") -> LLMResponse:
        """The /sufia/llm/response record of a call that got no usable reply."""
        return LLMResponse(
            call_index=call_index,
            purpose=purpose,
            text="",
            model_id=model_id,
            attempts=self.attempts,
            error=f"{self.kind}: {self}",
            # What exact replay needs to raise the same error again (raw is not compared).
            raw={"error": {"kind": self.kind, "cause": self.cause, "status": self.status, "message": str(self)}},
            sim_time_s=sim_time_s,
            wall_time_s=wall_time_s,
        )


def default_cause(kind: str, status: int | None) -> str:
    """The short cause of an LLMError when the backend did not name a finer one."""
    if kind == "http_status" and status is not None:
        return f"HTTP {status}"
    return {"timeout": "timeout", "connection": "connection failed", "malformed": "protocol mismatch",
            "config": "backend unusable", "http_status": "HTTP error"}.get(kind, kind)


def error_from_record(response: LLMResponse) -> LLMError:
    """The LLMError a recorded failed call raised (exact replay raises it again, word for word)."""
    saved = (response.raw or {}).get("error") if isinstance(response.raw, dict) else None
    if isinstance(saved, dict) and saved.get("kind") and saved.get("message") is not None:
        return LLMError(str(saved["message"]), kind=saved["kind"], status=saved.get("status"),
                        cause=saved.get("cause"), attempts=response.attempts)
    return LLMError(f"recorded failure replayed: {response.error}", kind="config", attempts=response.attempts)


@dataclass
class LLMReply:
    text: str
    finish_reason: str | None
    usage: TokenUsage
    latency_s: float
    model_id: str
    fingerprint: str | None
    attempts: int
    raw: dict[str, Any]
    parameters: dict[str, Any] = field(default_factory=dict)  # exactly what was sent
    retry_errors: list[str] = field(default_factory=list)  # what failed before the answer came
    cache_hit: bool = False  # answered from the store's response cache, no provider call
    stream_chunks: int | None = None  # streamed answers: SSE chunks received
    time_to_first_token_s: float | None = None  # streamed answers: request sent -> first text

    @classmethod
    def from_record(cls, response: LLMResponse, *, attempts: int | None = None, cache_hit: bool = False) -> LLMReply:
        """A recorded response served again (exact replay, response cache): no provider call, no latency."""
        return cls(
            text=response.text,
            finish_reason=response.finish_reason,
            usage=response.usage,
            latency_s=0.0,
            model_id=response.model_id,
            fingerprint=response.fingerprint,
            attempts=response.attempts if attempts is None else attempts,
            raw=response.raw or {},
            cache_hit=cache_hit,
        )

    def to_record(self, call_index: int, *, sim_time_s: float = 0.0, wall_time_s: float = 0.0,
                  purpose: LLMPurpose = "planner") -> LLMResponse:
        return LLMResponse(
            call_index=call_index,
            purpose=purpose,
            text=self.text,
            finish_reason=self.finish_reason,
            usage=self.usage,
            latency_s=self.latency_s,
            model_id=self.model_id,
            fingerprint=self.fingerprint,
            attempts=self.attempts,
            raw=self.raw,
            cache_hit=self.cache_hit,
            stream_chunks=self.stream_chunks,
            time_to_first_token_s=self.time_to_first_token_s,
            sim_time_s=sim_time_s,
            wall_time_s=wall_time_s,
        )


@dataclass(frozen=True)
class RetryPolicy:
    """Bounded exponential backoff: delay_k = min(max_backoff_s, initial_backoff_s * multiplier**k).

    No jitter, so a run with the same failures waits the same times. A 429's Retry-After header is
    honoured when it is shorter than ``max_backoff_s``.

    ``timeout_s`` is a total deadline per attempt, from sending the request to the last byte of
    the body (a server that drips its answer is cut off there). ``call_budget_s`` bounds one call,
    attempts and waits together: no retry starts that could not finish inside it. With the
    defaults a call takes at most 3 x 60 s + 3 s of backoff, cut to 150 s by the budget.
    """

    max_attempts: int = 3
    initial_backoff_s: float = 1.0
    multiplier: float = 2.0
    max_backoff_s: float = 20.0
    timeout_s: float = 60.0
    call_budget_s: float = 150.0

    def delay(self, retry_index: int) -> float:
        return min(self.max_backoff_s, self.initial_backoff_s * self.multiplier**retry_index)


class RetryableError(Exception):
    """Raised by a provider's single attempt when trying again may help."""

    def __init__(self, message: str, *, kind: ErrorKind, status: int | None = None, retry_after_s: float | None = None,
                 cause: str | None = None):
        self.kind, self.status, self.retry_after_s = kind, status, retry_after_s
        self.cause = cause or default_cause(kind, status)
        super().__init__(message)


def connection_failure(error: Exception, describe: str) -> Exception:
    """Refused, DNS and TLS failures do not pass by waiting: an LLMError at once. Others are retried."""
    chain: list[BaseException] = []
    seen: BaseException | None = error
    while seen is not None and len(chain) < 10:
        chain.append(seen)
        seen = seen.__cause__ or seen.__context__
    text = " ".join(str(e) for e in chain).lower()
    if any(isinstance(e, ConnectionRefusedError) for e in chain) or "connection refused" in text:
        cause = "connection refused"
    elif any(isinstance(e, socket.gaierror) for e in chain) or "name or service not known" in text or "name resolution" in text:
        cause = "DNS failure"
    elif any(isinstance(e, ssl.SSLError) for e in chain) or "certificate" in text or "ssl" in text:
        cause = "TLS error"
    else:
        return RetryableError(f"connection failed: {error}", kind="connection")
    detail = next((str(e) for e in reversed(chain) if str(e)), str(error))
    return LLMError(f"{describe}: {cause}: {detail}", kind="connection", cause=cause)


T = TypeVar("T")


def with_retries(
    attempt: Callable[[], T], policy: RetryPolicy, *, describe: str, sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> tuple[T, int, list[str]]:
    """Run ``attempt`` until it succeeds; returns (result, attempts, errors of the failed attempts).

    ``attempt`` raises :class:`RetryableError` for what may pass (timeouts, 429, 5xx) and
    :class:`LLMError` for what will not. After ``policy.max_attempts`` the last error becomes an
    LLMError naming ``describe`` (the model and endpoint).
    """
    errors: list[str] = []
    started = clock()
    for index in range(policy.max_attempts):
        try:
            return attempt(), index + 1, errors
        except RetryableError as error:
            errors.append(str(error))
            delay = policy.delay(index)
            if error.retry_after_s is not None:
                delay = min(max(error.retry_after_s, 0.0), policy.max_backoff_s)
            # A retry that may not end inside the call's budget is not started.
            over_budget = clock() - started + delay + policy.timeout_s > policy.call_budget_s
            if index + 1 == policy.max_attempts or over_budget:
                why = f"{index + 1} attempts" + (f", call budget {policy.call_budget_s:g} s" if over_budget and index + 1 < policy.max_attempts else "")
                raise LLMError(
                    f"{describe}: {error} (gave up after {why})",
                    kind=error.kind,
                    attempts=index + 1,
                    status=error.status,
                    cause=error.cause,
                ) from None
            sleep(delay)
        except LLMError as error:
            error.attempts = index + 1
            raise
    raise AssertionError("unreachable")  # max_attempts >= 1


class LLMBackend(ABC):
    """A model: takes the conversation, returns the next assistant message.

    A provider's class is built by the model registry as ``Class(spec, **options)``.
    """

    info: ModelInfo
    remote: ClassVar[bool] = False  # talks to a server: the registry gives it an API key and a retry policy
    plays_one_task: ClassVar[bool] = False  # a scripted planner: the registry gives it the trial's task name
    takes_images: ClassVar[bool] = False  # implements complete_with_image (a vision model, --scene-context)

    if TYPE_CHECKING:  # the constructor every provider has (each declares its own options)
        def __init__(self, spec: Any, **options: Any) -> None: ...

    @abstractmethod
    def complete(self, messages: list[ChatMessage], parameters: dict[str, Any]) -> LLMReply:
        """The reply to ``messages``; ``parameters`` override the model's defaults for this call.

        Raises :class:`LLMError` when no usable reply came back.
        """

    def complete_with_image(self, messages: list[ChatMessage], parameters: dict[str, Any], image_png: bytes) -> LLMReply:
        """The reply to ``messages`` whose last (user) message also carries the PNG image ``image_png``.

        Only backends with ``takes_images`` implement it; the CLI refuses the others up front.
        """
        raise LLMError(f"model {self.info.name!r} (provider {self.info.provider}) does not take images",
                       kind="config", cause="model takes no images")

    def close(self) -> None:  # noqa: B027 - optional hook: a backend without connections keeps this no-op
        """Release connections; backends are also context managers."""

    def __enter__(self) -> LLMBackend:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def request_sha256(model_id: str, messages: list[ChatMessage], parameters: dict[str, Any],
                   image_sha256s: tuple[str, ...] = ()) -> str:
    """Canonical hash of a request (LLMRequest.request_sha256): replay looks answers up by it.
    A request with images also covers their sha256s; one without hashes exactly as before images."""
    document: dict[str, Any] = {
        "model_id": model_id,
        "messages": [message.model_dump() for message in messages],
        "parameters": parameters,
    }
    if image_sha256s:
        document["image_sha256s"] = list(image_sha256s)
    return hashlib.sha256(canonical_bytes(document)).hexdigest()


def request_record(call_index: int, model_id: str, messages: list[ChatMessage], parameters: dict[str, Any], *,
                   sim_time_s: float = 0.0, wall_time_s: float = 0.0, purpose: LLMPurpose = "planner",
                   images: tuple[ImageReference, ...] = ()) -> LLMRequest:
    """The /sufia/llm/request record, with its canonical hash."""
    return LLMRequest(
        call_index=call_index,
        model_id=model_id,
        messages=list(messages),
        parameters=dict(parameters),
        request_sha256=request_sha256(model_id, messages, parameters, tuple(image.sha256 for image in images)),
        purpose=purpose,
        images=list(images),
        sim_time_s=sim_time_s,
        wall_time_s=wall_time_s,
    )
