"""A real OpenAI-compatible chat-completions server on 127.0.0.1, for tests.

It serves a script of behaviours, one per POST /v1/chat/completions, in order, and records every
request it receives::

    with ChatServer([Reply("Plan: ...\\n```python\\ndetect_object('needle')\\n```"), Status(500)]) as server:
        backend = OpenAIBackend(spec_with(base_url=server.base_url))
        ...
        assert server.requests[0].body["temperature"] == 0

Behaviours: :class:`Reply` (an answer; streamed as server-sent events, as Ollama, vLLM and
llama.cpp server stream, when the request says ``"stream": true`` or the Reply says so),
:class:`Delay` (sleep, then answer: triggers client timeouts), :class:`Drip` (send the headers,
then the body one byte at a time: a hung server that never trips a read timeout), :class:`Status` (an HTTP error status such as 500 or 429, optional Retry-After),
:class:`Malformed` (any body, e.g. not JSON or JSON without choices). When the script runs out the
server answers 500 with "script exhausted", which a test sees as a failure. GET /v1/models lists
the model names given. POST /v1/messages serves the same script in the Anthropic Messages format
(for the optional Anthropic backend). :func:`load_script` reads fixtures/conversations/*.json.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures" / "conversations"


@dataclass(frozen=True)
class Reply:
    text: str | None
    finish_reason: str = "stop"
    fingerprint: str | None = "fp_sufia_chat_server"
    usage: tuple[int, int] | None = None  # (prompt, completion); default: characters / 4
    stream: bool | None = None  # None: stream when the request asks for it
    stream_usage: bool | None = None  # None: a usage chunk when stream_options.include_usage is set


@dataclass(frozen=True)
class Drip:
    then: Reply
    bytes_per_s: float = 1.0


@dataclass(frozen=True)
class Delay:
    seconds: float
    then: Reply | None = None  # None: answer "late" after the delay


@dataclass(frozen=True)
class Status:
    code: int
    message: str = "scripted error"
    retry_after_s: float | None = None


@dataclass(frozen=True)
class Malformed:
    body: str
    content_type: str = "application/json"
    code: int = 200


@dataclass(frozen=True)
class Respond:
    """Compute the answer from the request (the parsed JSON body): a scripted model whose replies
    depend on what the conversation printed, e.g. the positions detect_object reported."""

    answer: Callable[[Any], str]


Behaviour = Reply | Delay | Status | Malformed | Respond | Drip


@dataclass(frozen=True)
class ReceivedRequest:
    method: str
    path: str
    headers: dict[str, str]  # names in lower case
    body: Any  # parsed JSON, or None


@dataclass
class ChatServer:
    """Context manager: starts on an ephemeral port in a background thread, stops on exit."""

    script: list[Behaviour] = field(default_factory=list)
    models: tuple[str, ...] = ("gpt-4-turbo",)
    requests: list[ReceivedRequest] = field(default_factory=list, init=False)

    def __post_init__(self):
        self.script = list(self.script)
        self._lock = threading.Lock()
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        assert self._server is not None, "ChatServer is not running"
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/v1"

    @property
    def root_url(self) -> str:
        """Base URL without /v1 (the Anthropic SDK adds /v1/messages itself)."""
        return self.base_url[: -len("/v1")]

    @property
    def chat_requests(self) -> list[ReceivedRequest]:
        """The requests that consumed a behaviour (chat completions or Anthropic messages)."""
        return [request for request in self.requests if request.path.endswith(_ANSWERING_ROUTES)]

    def push(self, *behaviours: Behaviour) -> None:
        with self._lock:
            self.script.extend(behaviours)

    def remaining(self) -> int:
        with self._lock:
            return len(self.script)

    def __enter__(self) -> ChatServer:
        server = ThreadingHTTPServer(("127.0.0.1", 0), _handler_for(self))
        server.daemon_threads = True
        server.block_on_close = False  # a handler still sleeping in a Delay must not block exit
        self._server = server
        # A short poll interval: shutdown() waits for the serve loop's next poll.
        self._thread = threading.Thread(
            target=server.serve_forever, kwargs={"poll_interval": 0.02}, name="chat-server", daemon=True
        )
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        assert self._server is not None and self._thread is not None
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)

    def _next(self) -> Behaviour | None:
        with self._lock:
            return self.script.pop(0) if self.script else None

    def _record(self, request: ReceivedRequest) -> None:
        with self._lock:
            self.requests.append(request)


def load_script(path: Path | str) -> list[Behaviour]:
    """Behaviours from a fixture: {"messages": [...]} serves its assistant turns in order;
    {"script": [{"reply": TEXT}, {"status": 500}, {"delay_s": 2}, {"malformed": BODY}]} is explicit."""
    path = Path(path)
    if not path.is_absolute() and not path.exists():
        path = FIXTURES / path
    document = json.loads(path.read_text(encoding="utf-8"))
    if "messages" in document:
        return [Reply(message["content"]) for message in document["messages"] if message["role"] == "assistant"]
    behaviours: list[Behaviour] = []
    for step in document["script"]:
        if "reply" in step:
            behaviours.append(Reply(step["reply"], finish_reason=step.get("finish_reason", "stop")))
        elif "status" in step:
            behaviours.append(Status(step["status"], step.get("message", "scripted error"), step.get("retry_after_s")))
        elif "delay_s" in step:
            then = Reply(step["then"]) if "then" in step else None
            behaviours.append(Delay(step["delay_s"], then))
        elif "malformed" in step:
            behaviours.append(Malformed(step["malformed"], step.get("content_type", "application/json")))
        else:
            raise ValueError(f"{path}: unknown script step {step!r}")
    return behaviours


def completion_body(reply: Reply, request: Any, model: str) -> dict[str, Any]:
    messages = request.get("messages", []) if isinstance(request, dict) else []
    prompt_chars = sum(len(str(message.get("content", ""))) for message in messages)
    prompt_tokens, completion_tokens = reply.usage or (prompt_chars // 4, len(reply.text or "") // 4)
    return {
        "id": f"chatcmpl-sufia-{len(messages)}",
        "object": "chat.completion",
        "created": 0,
        "model": model,
        "system_fingerprint": reply.fingerprint,
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": reply.text},
                "finish_reason": reply.finish_reason,
            }
        ],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }


_ANSWERING_ROUTES = ("/chat/completions", "/messages")


def stream_pieces(text: str | None) -> list[str]:
    """How the server splits an answer into deltas: words with their trailing space, as tokens come."""
    if not text:
        return []
    pieces, current = [], ""
    for char in text:
        current += char
        if char in " \n":
            pieces.append(current)
            current = ""
    return pieces + ([current] if current else [])


def stream_events(reply: Reply, request: Any, model: str, with_usage: bool) -> list[str]:
    """The SSE lines of a streamed chat completion: a role delta with the first piece, one chunk
    per piece, a finish chunk, a usage chunk (when asked for), then [DONE]."""
    whole = completion_body(reply, request, model)
    base = {"id": whole["id"], "object": "chat.completion.chunk", "created": 0, "model": model,
            "system_fingerprint": reply.fingerprint}
    chunks = []
    for index, piece in enumerate(stream_pieces(reply.text)):
        delta = {"role": "assistant", "content": piece} if index == 0 else {"content": piece}
        chunks.append({**base, "choices": [{"index": 0, "delta": delta, "finish_reason": None}]})
    chunks.append({**base, "choices": [{"index": 0, "delta": {}, "finish_reason": reply.finish_reason}]})
    if with_usage:
        chunks.append({**base, "choices": [], "usage": whole["usage"]})
    return [f"data: {json.dumps(chunk)}\n\n" for chunk in chunks] + ["data: [DONE]\n\n"]


def anthropic_body(reply: Reply, request: Any, model: str) -> dict[str, Any]:
    openai_style = completion_body(reply, request, model)
    usage = openai_style["usage"]
    stop_reason = {"stop": "end_turn", "length": "max_tokens"}.get(reply.finish_reason, reply.finish_reason)
    return {
        "id": "msg_sufia",
        "type": "message",
        "role": "assistant",
        "model": model,
        "content": [{"type": "text", "text": reply.text or ""}] if reply.text else [],
        "stop_reason": stop_reason,
        "stop_sequence": None,
        "usage": {"input_tokens": usage["prompt_tokens"], "output_tokens": usage["completion_tokens"]},
    }


def _handler_for(server: ChatServer) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"
        disable_nagle_algorithm = True  # headers and body are separate writes: avoid 40 ms delayed-ACK stalls

        def log_message(self, format: str, *args: Any) -> None:  # keep test output clean
            return None

        def do_GET(self) -> None:
            server._record(ReceivedRequest("GET", self.path, _lower(self.headers), None))
            if self.path.rstrip("/").endswith("/models"):
                data = [{"id": name, "object": "model", "created": 0, "owned_by": "sufia"} for name in server.models]
                self._send(200, json.dumps({"object": "list", "data": data}))
            else:
                self._send(404, json.dumps({"error": {"message": f"no route {self.path}"}}))

        def do_POST(self) -> None:
            length = int(self.headers.get("content-length") or 0)
            raw = self.rfile.read(length)
            try:
                body = json.loads(raw) if raw else None
            except json.JSONDecodeError:
                body = None
            server._record(ReceivedRequest("POST", self.path, _lower(self.headers), body))
            path = self.path.rstrip("/")
            if not path.endswith(_ANSWERING_ROUTES):
                self._send(404, json.dumps({"error": {"message": f"no route {self.path}"}}))
                return
            answer = anthropic_body if path.endswith("/messages") else completion_body
            behaviour = server._next()
            model = body.get("model", "unknown") if isinstance(body, dict) else "unknown"
            if behaviour is None:
                self._send(500, json.dumps({"error": {"message": "chat_server: script exhausted"}}))
            elif isinstance(behaviour, Drip):
                self._drip(json.dumps(answer(behaviour.then, body, model)).encode(), behaviour.bytes_per_s)
            elif isinstance(behaviour, (Reply, Respond)):
                reply = behaviour if isinstance(behaviour, Reply) else Reply(behaviour.answer(body))
                asked = isinstance(body, dict) and bool(body.get("stream"))
                if (asked if reply.stream is None else reply.stream) and answer is completion_body:
                    options = body.get("stream_options") if isinstance(body, dict) else None
                    usage = bool((options or {}).get("include_usage")) if reply.stream_usage is None else reply.stream_usage
                    self._stream(stream_events(reply, body, model, usage))
                else:
                    self._send(200, json.dumps(answer(reply, body, model)))
            elif isinstance(behaviour, Delay):
                time.sleep(behaviour.seconds)
                late = behaviour.then or Reply("late answer")
                self._send(200, json.dumps(answer(late, body, model)))
            elif isinstance(behaviour, Status):
                headers = {}
                if behaviour.retry_after_s is not None:
                    headers["Retry-After"] = f"{behaviour.retry_after_s:g}"
                error = {
                    "type": "error",
                    "error": {"message": behaviour.message, "type": "scripted", "code": behaviour.code},
                }
                self._send(behaviour.code, json.dumps(error), headers)
            else:
                self._send(behaviour.code, behaviour.body, {}, behaviour.content_type)

        def _stream(self, events: list[str]) -> None:
            """Server-sent events, chunked, flushed event by event (as a token stream arrives)."""
            try:
                self.send_response(200)
                self.send_header("Content-Type", "text/event-stream")
                self.send_header("Cache-Control", "no-cache")
                self.send_header("Transfer-Encoding", "chunked")
                self.end_headers()
                for event in events:
                    data = event.encode("utf-8")
                    self.wfile.write(f"{len(data):x}\r\n".encode() + data + b"\r\n")
                    self.wfile.flush()
                self.wfile.write(b"0\r\n\r\n")
            except (BrokenPipeError, ConnectionResetError):
                pass

        def _drip(self, data: bytes, bytes_per_s: float) -> None:
            try:
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.flush()
                for index in range(len(data)):
                    time.sleep(1.0 / bytes_per_s)
                    self.wfile.write(data[index:index + 1])
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError, OSError):
                pass  # the client gave up at its deadline

        def _send(self, code: int, text: str, headers: dict[str, str] | None = None,
                  content_type: str = "application/json") -> None:
            data = text.encode("utf-8")
            try:
                self.send_response(code)
                self.send_header("Content-Type", content_type)
                self.send_header("Content-Length", str(len(data)))
                for name, value in (headers or {}).items():
                    self.send_header(name, value)
                self.end_headers()
                self.wfile.write(data)
            except (BrokenPipeError, ConnectionResetError):
                pass  # the client gave up (timeout); nothing to tell it

    return Handler


def _lower(headers) -> dict[str, str]:
    """Header names in lower case (HTTP names are case-insensitive; clients differ)."""
    return {name.lower(): value for name, value in headers.items()}
