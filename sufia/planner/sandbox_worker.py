"""The code worker: the process in which the LLM's code runs, confined (see sandbox_confine).

It holds the trial's namespace and nothing of the evaluator: the API functions are stubs that
send the call over the socket and wait for the evaluator's answer (a value, printed text, an
error to raise in the code, or a signal that ends the block). Messages, in order:

    evaluator -> worker  {"op": "run", "code", "filename", "api": [names], "max_steps", "time_limit_s"}
    worker -> evaluator  {"op": "call", "name", "args", "kwargs"}          (any number)
    evaluator -> worker  {"op": "reply", "printed", "value" | "error": [type, message] | "signal": [kind, message]}
    worker -> evaluator  {"op": "done", "result": {ExecResult fields}}
"""

from __future__ import annotations

import builtins
import socket
import sys
from collections.abc import Callable
from typing import Any

from sufia.planner import sandbox_wire as wire
from sufia.planner.sandbox import BudgetExceeded, ExecResult, new_namespace, run_code


class ApiError(Exception):
    """An API function refused its arguments (the evaluator's message, as raised in-process)."""


class TransferControl(BaseException):
    """Control went back to the surgeon: ends the block, cannot be caught (as in-process)."""


_SIGNALS: dict[str, type[BaseException]] = {
    "TransferControl": TransferControl,
    "KeyboardInterrupt": KeyboardInterrupt,
}
_BUILTIN_ERRORS = {
    name: getattr(builtins, name)
    for name in ("TypeError", "ValueError", "IndexError", "KeyError", "AttributeError", "ZeroDivisionError",
                 "OverflowError", "RuntimeError", "LookupError", "ArithmeticError", "NotImplementedError")
}


def serve(sock: socket.socket) -> None:
    """Run blocks until the evaluator closes the socket."""
    namespace = new_namespace()
    while True:
        try:
            request = wire.receive(sock)
        except (wire.WireError, OSError):
            return
        if request.get("op") != "run":
            return
        stubs = {name: _stub(sock, name) for name in request["api"]}
        result = run_code(request["code"], stubs, namespace=namespace, filename=request["filename"],
                          max_steps=request["max_steps"], time_limit_s=request["time_limit_s"])
        wire.send(sock, {"op": "done", "result": _result_message(result)})


def _stub(sock: socket.socket, name: str) -> Callable[..., Any]:
    def api_function(*args: Any, **kwargs: Any) -> Any:
        wire.send(sock, {"op": "call", "name": name, "args": [wire.encode(a) for a in args],
                         "kwargs": {key: wire.encode(value) for key, value in kwargs.items()}})
        reply = wire.receive(sock)
        if reply.get("printed"):
            print(reply["printed"], end="")  # the run's captured print: output stays in call order
        if "signal" in reply:
            kind, message = reply["signal"]
            if kind == "stop":
                raise BudgetExceeded(message)
            raise _SIGNALS[kind](message) if kind != "KeyboardInterrupt" else KeyboardInterrupt()
        if "error" in reply:
            kind, message = reply["error"]
            raise _error_class(kind)(message)
        return wire.decode(reply.get("value"))

    api_function.__name__ = api_function.__qualname__ = name
    return api_function


def _error_class(name: str) -> type[Exception]:
    if name == "ApiError":
        return ApiError
    return _BUILTIN_ERRORS.get(name) or type(name, (Exception,), {})


def _result_message(result: ExecResult) -> dict[str, Any]:
    return {
        "accepted": result.accepted, "rejection": result.rejection, "stdout": result.stdout,
        "exception": result.exception, "duration_s": result.duration_s, "steps": result.steps,
        "api_time_s": result.api_time_s, "stopped": result.stopped,
        "signal": None if result.signal is None else type(result.signal).__name__,
    }


def main(fd: int) -> None:  # pragma: no cover - runs in the forked worker
    sock = socket.socket(fileno=fd)
    try:
        serve(sock)
    finally:
        sys.stdout.flush()
