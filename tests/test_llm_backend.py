"""The OpenAI-compatible backend against a real HTTP server on 127.0.0.1."""

import json
import time

import pytest
from chat_server import FIXTURES, ChatServer, Delay, Drip, Reply, Status, load_script, stream_pieces

from sufia.llm.base import LLMError, RetryPolicy, request_record, request_sha256
from sufia.llm.registry import make_backend
from sufia.planner import feedback
from sufia.planner.code_blocks import extract_code_blocks
from sufia.planner.sandbox import new_namespace, run_code
from sufia.records import ChatMessage

# Short backoff, generous timeout: a loaded CI machine must not turn a normal answer into a retry.
FAST = RetryPolicy(max_attempts=3, initial_backoff_s=0.01, multiplier=2.0, max_backoff_s=0.05, timeout_s=10.0)
IMPATIENT = RetryPolicy(max_attempts=3, initial_backoff_s=0.01, multiplier=2.0, max_backoff_s=0.05, timeout_s=0.25)
MESSAGES = [
    ChatMessage(role="system", content="You are SuFIA."),
    ChatMessage(role="user", content="Pick up the needle and lift it."),
]


@pytest.fixture(autouse=True)
def isolated_registry(monkeypatch, tmp_path):
    monkeypatch.delenv("SUFIA_MODELS", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))


def backend_for(server, retry=FAST, **options):
    # "mixtral" is an Ollama entry (no key); point it at the loopback server.
    return make_backend("mixtral", base_url=server.base_url, retry=retry, **options)


def test_scripted_answer_and_what_was_sent():
    answer = "Plan: detect the needle.\n```python\ndetect_object('needle')\n```"
    with ChatServer([Reply(answer)]) as server, backend_for(server) as backend:
        reply = backend.complete(MESSAGES, {})
    assert reply.text == answer and reply.finish_reason == "stop"
    assert reply.attempts == 1 and reply.retry_errors == []
    assert reply.model_id == "mixtral" and reply.fingerprint == "fp_sufia_chat_server"
    assert reply.usage.prompt_tokens == (len("You are SuFIA.") + len("Pick up the needle and lift it.")) // 4
    assert reply.latency_s > 0 and reply.raw["choices"][0]["message"]["content"] == answer
    assert backend.info.fingerprint == "fp_sufia_chat_server" and backend.info.provider == "openai"
    [request] = server.chat_requests
    assert request.body["model"] == "mixtral"
    assert request.body["messages"] == [message.model_dump() for message in MESSAGES]
    assert (request.body["temperature"], request.body["seed"], request.body["max_tokens"]) == (0.0, 0, 2048)
    assert reply.parameters == {"temperature": 0.0, "seed": 0, "max_tokens": 2048}
    assert request.headers["authorization"] == "Bearer not-needed"
    record = reply.to_record(call_index=3)
    assert record.call_index == 3 and record.text == answer and record.attempts == 1


def test_parameters_arrive_in_the_request():
    with ChatServer([Reply("ok")]) as server, backend_for(server) as backend:
        reply = backend.complete(MESSAGES, {"temperature": 0.7, "seed": 42, "max_tokens": 128, "top_k": 5})
    body = server.chat_requests[0].body
    assert (body["temperature"], body["seed"], body["max_tokens"], body["top_k"]) == (0.7, 42, 128, 5)
    assert reply.parameters == {"temperature": 0.7, "seed": 42, "max_tokens": 128, "top_k": 5}


def test_timeouts_are_retried_then_llm_error():
    with ChatServer([Delay(2.0), Delay(2.0), Delay(2.0)]) as server, backend_for(server, IMPATIENT) as backend:
        with pytest.raises(LLMError) as caught:
            backend.complete(MESSAGES, {})
        assert len(server.chat_requests) == 3
    error = caught.value
    assert error.kind == "timeout" and error.attempts == 3
    assert "timed out after 0.25 s" in str(error) and "3 attempts" in str(error) and "mixtral" in str(error)
    record = error.to_record(call_index=0, model_id="mixtral")
    assert record.error.startswith("timeout: ") and record.attempts == 3 and record.text == ""


def test_500_then_success_counts_the_retry():
    with ChatServer([Status(500, "upstream overloaded"), Reply("second time lucky")]) as server:
        with backend_for(server) as backend:
            reply = backend.complete(MESSAGES, {})
    assert reply.text == "second time lucky" and reply.attempts == 2
    assert reply.retry_errors and "HTTP 500" in reply.retry_errors[0] and "upstream overloaded" in reply.retry_errors[0]
    assert reply.to_record(0).attempts == 2


def test_429_backoff_honours_retry_after_then_exponential():
    waits = []

    def sleep(seconds):
        waits.append(seconds)

    policy = RetryPolicy(max_attempts=4, initial_backoff_s=0.01, multiplier=3.0, max_backoff_s=0.5, timeout_s=2)
    script = [Status(429, "slow down", retry_after_s=0.2), Status(429), Status(503), Reply("ok")]
    with ChatServer(script) as server, backend_for(server, retry=policy, sleep=sleep) as backend:
        reply = backend.complete(MESSAGES, {})
    assert reply.attempts == 4
    assert waits == [0.2, 0.03, pytest.approx(0.09)]  # Retry-After, then 0.01 * 3**k


def test_429_exhausted_and_client_errors_not_retried():
    with ChatServer([Status(429)] * 3) as server, backend_for(server) as backend, pytest.raises(LLMError) as caught:
        backend.complete(MESSAGES, {})
    assert caught.value.status == 429 and caught.value.attempts == 3 and "HTTP 429" in str(caught.value)

    with ChatServer([Status(401, "invalid api key"), Reply("never served")]) as server:
        with backend_for(server) as backend, pytest.raises(LLMError) as caught:
            backend.complete(MESSAGES, {})
        assert len(server.chat_requests) == 1 and server.remaining() == 1
    assert caught.value.kind == "http_status" and caught.value.attempts == 1
    assert "HTTP 401" in str(caught.value) and "invalid api key" in str(caught.value)


def test_malformed_answers_fixture():
    with ChatServer(load_script(FIXTURES / "malformed.json")) as server, backend_for(server) as backend:
        for expected in ("not JSON", "no choices", "without a message"):
            with pytest.raises(LLMError, match=expected) as caught:
                backend.complete(MESSAGES, {})
            assert caught.value.kind == "malformed"
        empty = backend.complete(MESSAGES, {})
        assert empty.text == ""  # well-formed but empty: the loop counts it as an error
        no_code = backend.complete(MESSAGES, {})
        assert no_code.text and extract_code_blocks(no_code.text) == []
        assert server.remaining() == 0


def test_null_content_is_an_empty_reply():
    with ChatServer([Reply(None, finish_reason="content_filter")]) as server, backend_for(server) as backend:
        reply = backend.complete(MESSAGES, {})
    assert reply.text == "" and reply.finish_reason == "content_filter"


def test_connection_refused_is_an_llm_error_at_once():
    with ChatServer() as server:
        url = server.base_url
    # The default policy's backoff ladder would take seconds; a refused port must not wait for it.
    backend = make_backend("mixtral", base_url=url)
    started = time.monotonic()
    with pytest.raises(LLMError) as caught:
        backend.complete(MESSAGES, {})
    assert time.monotonic() - started < 2.0
    assert caught.value.kind == "connection" and caught.value.attempts == 1
    assert caught.value.cause == "connection refused"


def test_a_dripping_server_ends_within_the_deadline():
    """One byte a second resets every read timeout; the attempt's total deadline still ends it."""
    policy = RetryPolicy(max_attempts=2, initial_backoff_s=0.01, max_backoff_s=0.05, timeout_s=1.5, call_budget_s=10)
    with ChatServer([Drip(Reply("never finished"), bytes_per_s=1.0)] * 2) as server, backend_for(server, policy) as backend:
        started = time.monotonic()
        with pytest.raises(LLMError) as caught:
            backend.complete(MESSAGES, {})
        elapsed = time.monotonic() - started
        assert len(server.chat_requests) == 2
    assert caught.value.kind == "timeout" and caught.value.cause == "timeout"
    assert 2 * 1.5 <= elapsed < 2 * 1.5 + 1.5, elapsed  # two attempts of 1.5 s, not the body's 300 s


def test_the_call_budget_bounds_all_attempts_together():
    policy = RetryPolicy(max_attempts=10, initial_backoff_s=0.01, max_backoff_s=0.05, timeout_s=0.5, call_budget_s=1.2)
    with ChatServer([Delay(3.0)] * 10) as server, backend_for(server, policy) as backend:
        started = time.monotonic()
        with pytest.raises(LLMError) as caught:
            backend.complete(MESSAGES, {})
        elapsed = time.monotonic() - started
        assert len(server.chat_requests) == 2  # a third attempt could not end inside 1.2 s
    assert elapsed < 1.2 and "call budget 1.2 s" in str(caught.value)


def test_the_default_policy_bounds_a_call_to_minutes():
    policy = RetryPolicy()
    worst = min(policy.call_budget_s, policy.max_attempts * policy.timeout_s + sum(policy.delay(i) for i in range(policy.max_attempts - 1)))
    assert worst <= 180


@pytest.mark.parametrize("usage", [True, False])
def test_a_streamed_answer_is_assembled(usage):
    answer = "Plan: detect the needle.\n```python\ndetect_object('needle')\n```"
    with ChatServer([Reply(answer, stream_usage=usage)]) as server, backend_for(server) as backend:
        reply = backend.complete(MESSAGES, {"stream": True})
    [request] = server.chat_requests
    assert request.body["stream"] is True
    assert reply.text == answer and reply.finish_reason == "stop"
    assert reply.fingerprint == "fp_sufia_chat_server" and backend.info.fingerprint == "fp_sufia_chat_server"
    assert reply.stream_chunks == len(stream_pieces(answer)) + 1 + usage  # pieces, the finish chunk, usage
    assert reply.time_to_first_token_s is not None and 0 < reply.time_to_first_token_s <= reply.latency_s
    expected_usage = (len("You are SuFIA.") + len("Pick up the needle and lift it.")) // 4 if usage else 0
    assert reply.usage.prompt_tokens == expected_usage
    record = reply.to_record(call_index=0)
    assert record.stream_chunks == reply.stream_chunks and record.text == answer


def test_a_stream_answered_to_a_plain_request_is_a_protocol_mismatch():
    with ChatServer([Reply("hello", stream=True)]) as server, backend_for(server) as backend:
        with pytest.raises(LLMError) as caught:
            backend.complete(MESSAGES, {})
    assert caught.value.kind == "malformed" and caught.value.cause == "protocol mismatch"
    assert "stream = true" in str(caught.value)


def test_models_endpoint_lists_the_models():
    import urllib.request

    with ChatServer(models=("gpt-4-turbo", "mixtral")) as server:
        with urllib.request.urlopen(server.base_url + "/models", timeout=5) as response:
            listing = json.load(response)
    assert [model["id"] for model in listing["data"]] == ["gpt-4-turbo", "mixtral"]


def test_needle_lift_conversation_served_extracted_and_run():
    """The GPT-4-style fixture, served over HTTP, gives code the sandbox runs against the API
    functions the prompt documents (recording stand-ins here; tests/test_trial_loop.py runs the real API)."""
    conversation = json.loads((FIXTURES / "needle_lift_gpt4.json").read_text())
    recorded_feedback = [m["content"] for m in conversation["messages"] if m["role"] == "user"][1:]
    calls = []

    def recorder(name, printed=None):
        def call(*args, **kwargs):
            calls.append((name, args))
            if printed:
                print(printed)
            return True if name == "verify_object" else None

        return call

    api = {
        name: recorder(name)
        for name in ("verify_object", "move_gripper", "rotate_gripper", "open_gripper", "close_gripper",
                     "transfer_control", "task_completed")
    }
    api["detect_object"] = recorder("detect_object", recorded_feedback[0])
    namespace = new_namespace()
    messages = [MESSAGES[0], ChatMessage(role="user", content=conversation["messages"][0]["content"])]
    with ChatServer(load_script(FIXTURES / "needle_lift_gpt4.json")) as server, backend_for(server) as backend:
        for _ in range(2):
            reply = backend.complete(messages, {})
            [code] = extract_code_blocks(reply.text)
            result = run_code(code, api, namespace=namespace)
            assert result.ok, result.exception or result.rejection
            messages += [ChatMessage(role="assistant", content=reply.text),
                         ChatMessage(role="user", content=feedback.executed([result.stdout.rstrip("\n")]))]
        assert len(server.chat_requests) == 2
        assert server.chat_requests[1].body["messages"][-1]["content"].startswith("Execution output:\nneedle: 1 instance found")
    names = [name for name, _ in calls]
    assert names == ["detect_object", "open_gripper", "move_gripper", "close_gripper", "move_gripper",
                     "verify_object", "task_completed"]
    assert calls[2][1] == (0, [[0.0311, 0.0018, 0.0109, 1.983], [0.0311, 0.0018, 0.0009, 1.983]])


def test_request_hash_is_canonical():
    first = request_sha256("m", MESSAGES, {"seed": 0, "temperature": 0.0})
    record = request_record(2, "m", MESSAGES, {"temperature": 0.0, "seed": 0})
    assert record.request_sha256 == first and record.call_index == 2 and record.messages == MESSAGES
    assert first == request_sha256("m", MESSAGES, {"temperature": 0.0, "seed": 0})
    assert first != request_sha256("m", MESSAGES, {"temperature": 0.1, "seed": 0})
