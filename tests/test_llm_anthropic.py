"""The optional Anthropic backend against the loopback server's Messages route."""

import pytest
from chat_server import ChatServer, Reply, Status

from sufia.llm.base import LLMError, RetryPolicy
from sufia.llm.registry import make_backend
from sufia.records import ChatMessage

pytest.importorskip("anthropic", reason="optional extra sufia[anthropic] not installed")

FAST = RetryPolicy(max_attempts=3, initial_backoff_s=0.01, max_backoff_s=0.05, timeout_s=10.0)
MESSAGES = [
    ChatMessage(role="system", content="You are SuFIA."),
    ChatMessage(role="user", content="Pick up the needle and lift it."),
]


@pytest.fixture(autouse=True)
def key(monkeypatch, tmp_path):
    monkeypatch.delenv("SUFIA_MODELS", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("ANTHROPIC_API_KEY", "sk-ant-test")


def test_answer_system_prompt_and_parameters():
    with ChatServer([Status(529, "overloaded"), Reply("Plan: detect.\n```python\ndetect_object('needle')\n```")]) as server:
        with make_backend("claude-example", base_url=server.root_url, retry=FAST) as backend:
            reply = backend.complete(MESSAGES, {"max_tokens": 512})
    assert reply.text.startswith("Plan: detect.") and reply.finish_reason == "end_turn"
    assert reply.attempts == 2 and "HTTP 529" in reply.retry_errors[0]
    assert reply.parameters == {"temperature": 0.0, "seed": 0, "max_tokens": 512}
    body = server.chat_requests[-1].body
    assert body["system"] == "You are SuFIA."
    assert body["messages"] == [{"role": "user", "content": "Pick up the needle and lift it."}]
    assert (body["temperature"], body["max_tokens"]) == (0.0, 512) and "seed" not in body
    headers = server.chat_requests[-1].headers  # SDK versions differ: x-api-key or a bearer token
    assert "sk-ant-test" in (headers.get("x-api-key", "") + headers.get("authorization", ""))


def test_client_error_is_not_retried():
    with ChatServer([Status(400, "bad request"), Reply("unused")]) as server:
        with make_backend("claude-example", base_url=server.root_url, retry=FAST) as backend:
            with pytest.raises(LLMError, match="HTTP 400") as caught:
                backend.complete(MESSAGES, {})
    assert caught.value.attempts == 1 and server.remaining() == 1
