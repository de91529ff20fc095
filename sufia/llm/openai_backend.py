"""OpenAI-compatible chat completions through the official ``openai`` SDK.

One backend for OpenAI itself and every server that speaks the protocol: Ollama, vLLM, llama.cpp
server. The SDK's own retries are off (``max_retries=0``) so that every attempt is ours to count,
time and record; the payload is parsed from the HTTP body here, so a malformed answer is reported
as such instead of surfacing as an attribute error deep in the loop.

``timeout_s`` is a total deadline per attempt, body included (sufia.llm.deadline). A refused
connection, a DNS failure and a TLS failure end the call at once: waiting does not fix them.
With ``stream = true`` in the parameters the answer is read as server-sent events (sse.py).
``complete_with_image`` sends the last user message as content parts, its text and the image as
a PNG data URL (the OpenAI vision format, also spoken by Ollama, vLLM and llama.cpp server).
"""

from __future__ import annotations

import base64
import json
import time
from typing import Any

import openai

from sufia.llm.base import LLMBackend, LLMError, LLMReply, RetryableError, RetryPolicy, connection_failure, with_retries
from sufia.llm.deadline import AttemptDeadline
from sufia.llm.sse import read_stream
from sufia.records import ChatMessage, TokenUsage

# Sent as named SDK arguments; anything else in the parameters goes into the JSON body as is
# (e.g. Ollama's "num_ctx", vLLM's "top_k").
_NAMED_PARAMETERS = frozenset(
    {"temperature", "seed", "max_tokens", "top_p", "stop", "frequency_penalty", "presence_penalty"}
)
_RETRYABLE_STATUS = frozenset({408, 409, 429})
LOCAL_SERVER_KEY = "not-needed"  # the SDK insists on a key; local servers ignore it


class OpenAIBackend(LLMBackend):
    remote = True
    takes_images = True

    def __init__(self, spec, *, api_key: str | None = None, retry: RetryPolicy | None = None, sleep=time.sleep):
        self.spec = spec
        self.retry = retry or RetryPolicy()
        self.info = spec.model_info()
        self._sleep = sleep
        self._deadline = AttemptDeadline()
        self._client = openai.OpenAI(
            api_key=api_key or LOCAL_SERVER_KEY,
            base_url=spec.base_url,
            timeout=self.retry.timeout_s,
            max_retries=0,
            http_client=openai.DefaultHttpxClient(event_hooks={"response": [self._deadline.on_response]}),
        )

    def close(self) -> None:
        self._client.close()

    def complete(self, messages: list[ChatMessage], parameters: dict[str, Any]) -> LLMReply:
        payload: list[dict[str, Any]] = [{"role": message.role, "content": message.content} for message in messages]
        return self._complete(payload, parameters)

    def complete_with_image(self, messages: list[ChatMessage], parameters: dict[str, Any], image_png: bytes) -> LLMReply:
        if not messages or messages[-1].role != "user":
            raise LLMError("an image goes with the last message, which must be the user's", kind="config")
        payload: list[dict[str, Any]] = [{"role": message.role, "content": message.content} for message in messages[:-1]]
        url = "data:image/png;base64," + base64.b64encode(image_png).decode("ascii")
        payload.append({"role": "user", "content": [{"type": "text", "text": messages[-1].content},
                                                    {"type": "image_url", "image_url": {"url": url}}]})
        return self._complete(payload, parameters)

    def _complete(self, payload: list[dict[str, Any]], parameters: dict[str, Any]) -> LLMReply:
        sent = self.spec.request_parameters(parameters)
        stream = bool(sent.get("stream"))
        named = {key: value for key, value in sent.items() if key in _NAMED_PARAMETERS}
        extra = {key: value for key, value in sent.items() if key not in _NAMED_PARAMETERS and key != "stream"}
        describe = f"model {self.spec.name!r} ({self.spec.model_id} at {self.spec.base_url})"
        timeout = self.retry.timeout_s

        def attempt() -> LLMReply:
            started = time.perf_counter()
            try:
                with self._deadline(timeout) as deadline:
                    try:
                        if stream:
                            reply = self._streamed(payload, named, extra, describe, started)
                        else:
                            response = self._client.chat.completions.with_raw_response.create(
                                model=self.spec.model_id, messages=payload,  # type: ignore[arg-type]  # openai types each role's message as its own TypedDict
                                extra_body=extra or None, **named
                            )
                            reply = _reply_from_body(_parse_body(response.http_response.text, describe), describe)
                    except LLMError:
                        raise
                    except Exception:
                        if deadline.fired:
                            raise _deadline_error(timeout) from None
                        raise
            except openai.APITimeoutError:
                raise _deadline_error(timeout) from None
            except openai.APIConnectionError as error:
                raise connection_failure(error, describe) from None
            except openai.APIStatusError as error:
                raise _status_error(error, describe) from None
            except Exception as error:
                # The body broke off while it was read (httpx's transport errors surface there
                # outside the SDK's mapping): a connection failure, tried again.
                if isinstance(error, OSError) or type(error).__module__.startswith(("httpx", "httpcore")):
                    raise RetryableError(f"connection broke while reading the answer: {error}", kind="connection") from None
                raise
            reply.latency_s = time.perf_counter() - started
            return reply

        reply, attempts, errors = with_retries(attempt, self.retry, describe=describe, sleep=self._sleep)
        reply.attempts, reply.parameters, reply.retry_errors = attempts, sent, errors
        if reply.fingerprint:
            self.info = self.info.model_copy(update={"fingerprint": reply.fingerprint})
        return reply

    def _streamed(self, payload, named, extra, describe: str, started: float) -> LLMReply:
        with self._client.chat.completions.with_streaming_response.create(
            model=self.spec.model_id, messages=payload, stream=True, stream_options={"include_usage": True},
            extra_body=extra or None, **named,
        ) as response:
            if "text/event-stream" not in response.headers.get("content-type", ""):
                # Some servers answer a stream request with one JSON body: read it as such.
                return _reply_from_body(_parse_body(response.http_response.read().decode("utf-8", "replace"), describe), describe)
            assembled = read_stream(response.iter_lines(), describe, started)
        return LLMReply(
            text=assembled.text, finish_reason=assembled.finish_reason, usage=assembled.usage, latency_s=0.0,
            model_id=assembled.model_id, fingerprint=assembled.fingerprint, attempts=1, raw=assembled.raw(),
            stream_chunks=assembled.chunks, time_to_first_token_s=assembled.time_to_first_token_s,
        )


def _deadline_error(timeout: float) -> RetryableError:
    return RetryableError(f"timed out after {timeout:g} s (total deadline of an attempt, body included)", kind="timeout")


def _status_error(error: openai.APIStatusError, describe: str) -> Exception:
    status = error.status_code
    detail = _error_detail(error)
    if status in _RETRYABLE_STATUS or status >= 500:
        return RetryableError(
            f"HTTP {status}{detail}", kind="http_status", status=status, retry_after_s=_retry_after(error)
        )
    return LLMError(f"{describe}: HTTP {status}{detail}", kind="http_status", status=status)


def _error_detail(error: openai.APIStatusError) -> str:
    try:
        text = error.response.text.strip()
    except Exception:  # a body that cannot be read says nothing more
        return ""
    return f": {text[:300]}" if text else ""


def _retry_after(error: openai.APIStatusError) -> float | None:
    value = error.response.headers.get("retry-after")
    try:
        return float(value) if value is not None else None
    except ValueError:
        return None  # an HTTP date; the backoff policy decides instead


def _parse_body(text: str, describe: str) -> dict[str, Any]:
    try:
        body = json.loads(text)
    except json.JSONDecodeError:
        hint = " (server-sent events: set stream = true in the model's parameters?)" if text.lstrip().startswith("data:") else ""
        raise LLMError(f"{describe}: malformed payload, not JSON{hint}: {text[:200]!r}", kind="malformed") from None
    if not isinstance(body, dict):
        raise LLMError(f"{describe}: malformed payload, expected a JSON object: {text[:200]!r}", kind="malformed")
    return body


def _reply_from_body(body: dict[str, Any], describe: str) -> LLMReply:
    choices = body.get("choices")
    if not isinstance(choices, list) or not choices:
        raise LLMError(f"{describe}: malformed payload, no choices in {json.dumps(body)[:200]}", kind="malformed")
    choice = choices[0]
    message = choice.get("message") if isinstance(choice, dict) else None
    if not isinstance(message, dict):
        raise LLMError(f"{describe}: malformed payload, choice without a message: {choice!r:.200}", kind="malformed")
    content = message.get("content")
    if content is not None and not isinstance(content, str):
        raise LLMError(f"{describe}: malformed payload, message content is {type(content).__name__}", kind="malformed")
    usage = body.get("usage")
    if not isinstance(usage, dict):
        usage = {}
    return LLMReply(
        text=content or "",
        finish_reason=choice.get("finish_reason"),
        usage=TokenUsage(
            prompt_tokens=int(usage.get("prompt_tokens") or 0),
            completion_tokens=int(usage.get("completion_tokens") or 0),
        ),
        latency_s=0.0,
        model_id=str(body.get("model") or ""),
        fingerprint=body.get("system_fingerprint"),
        attempts=1,
        raw=body,
    )
