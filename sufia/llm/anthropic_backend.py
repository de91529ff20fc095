"""Anthropic Messages API (optional: ``pip install 'sufia[anthropic]'``).

The system prompt goes into the request's ``system`` field; the rest of the conversation is sent
as messages. ``seed`` has no Anthropic equivalent: it is recorded with the parameters but not
sent. Errors and retries follow sufia.llm.base, like the OpenAI backend.
"""

from __future__ import annotations

import time
from typing import Any

from sufia.errors import UsageError
from sufia.llm.base import LLMBackend, LLMError, LLMReply, RetryableError, RetryPolicy, connection_failure, with_retries
from sufia.records import ChatMessage, TokenUsage

try:
    import anthropic
except ImportError as error:  # reported by the provider loader with the install hint
    raise ImportError(f"the anthropic package is not installed ({error})") from None

# Only max_tokens is a named argument in every SDK version; the sampling parameters go into the
# JSON body (newer SDKs no longer accept temperature as an argument). seed is not sent.
_UNSENT_PARAMETERS = frozenset({"seed"})


class AnthropicBackend(LLMBackend):
    remote = True

    def __init__(self, spec, *, api_key: str | None = None, retry: RetryPolicy | None = None, sleep=time.sleep):
        if not api_key:
            raise UsageError(f"model {spec.name!r} needs an API key (api_key_env in the model registry)")
        self.spec = spec
        self.retry = retry or RetryPolicy()
        self.info = spec.model_info()
        self._sleep = sleep
        client_options: dict[str, Any] = {"api_key": api_key, "timeout": self.retry.timeout_s, "max_retries": 0}
        if spec.base_url:
            client_options["base_url"] = spec.base_url
        self._client = anthropic.Anthropic(**client_options)

    def close(self) -> None:
        self._client.close()

    def complete(self, messages: list[ChatMessage], parameters: dict[str, Any]) -> LLMReply:
        sent = self.spec.request_parameters(parameters)
        body = {key: value for key, value in sent.items() if key not in _UNSENT_PARAMETERS | {"max_tokens"}}
        system = "\n\n".join(message.content for message in messages if message.role == "system")
        turns = [{"role": m.role, "content": m.content} for m in messages if m.role != "system"]
        describe = f"model {self.spec.name!r} ({self.spec.model_id}, Anthropic)"

        def attempt():
            started = time.perf_counter()
            try:
                response = self._client.messages.create(
                    model=self.spec.model_id,
                    system=system or anthropic.NOT_GIVEN,
                    messages=turns,
                    max_tokens=sent["max_tokens"],
                    extra_body=body or None,
                )
            except anthropic.APITimeoutError:
                raise RetryableError(f"timed out after {self.retry.timeout_s:g} s", kind="timeout") from None
            except anthropic.APIConnectionError as error:
                raise connection_failure(error, describe) from None
            except anthropic.APIStatusError as error:
                status = error.status_code
                if status in (408, 409, 429) or status >= 500:
                    raise RetryableError(f"HTTP {status}: {error.message}", kind="http_status", status=status) from None
                raise LLMError(f"{describe}: HTTP {status}: {error.message}", kind="http_status", status=status) from None
            return response, time.perf_counter() - started

        (response, latency), attempts, errors = with_retries(attempt, self.retry, describe=describe, sleep=self._sleep)
        blocks = getattr(response, "content", None)
        if not isinstance(blocks, list):
            raise LLMError(f"{describe}: malformed payload, no content list", kind="malformed", attempts=attempts)
        text = "".join(getattr(block, "text", "") for block in blocks if getattr(block, "type", "") == "text")
        usage = getattr(response, "usage", None)
        return LLMReply(
            text=text,
            finish_reason=getattr(response, "stop_reason", None),
            usage=TokenUsage(
                prompt_tokens=int(getattr(usage, "input_tokens", 0) or 0),
                completion_tokens=int(getattr(usage, "output_tokens", 0) or 0),
            ),
            latency_s=latency,
            model_id=str(getattr(response, "model", self.spec.model_id)),
            fingerprint=None,
            attempts=attempts,
            raw=response.model_dump(mode="json"),
            parameters=sent,
            retry_errors=errors,
        )
