"""The evaluator's side of a trial's code worker: send a block, answer its API calls, enforce limits.

One :class:`CodeWorker` per trial. The worker (forked by sufia.planner.sandbox_server, confined by
sufia.planner.sandbox_confine) holds the namespace; this side holds everything else. For each
block it checks the code (the AST policy, a first line), sends it, then answers each API call:
it validates the call against the limits, runs the real API function (which records it), and
sends back the value, the printed text, and the error or signal to raise in the code.

Limits that always end, each reached one is an error told to the LLM in one line:
- a wall-clock deadline per block on the worker's own time (API calls, which step the simulator,
  are not counted, but they are capped): past it the worker is killed, even inside one C call;
- memory and CPU rlimits in the worker (a MemoryError in the code, or a killed worker);
- API calls, perception calls and waypoints per block and per trial (what a trial can record);
- the text sent back: stdout and exception messages are cut.
If the worker dies (killed, crashed, or it sent something that is not a message), the block ends
with that error, and the next block starts a fresh worker with an empty namespace.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sufia.errors import SufiaError, UsageError
from sufia.planner import sandbox_wire as wire
from sufia.planner.sandbox import (
    DEFAULT_MAX_STEPS,
    DEFAULT_TIME_LIMIT_S,
    MAX_EXCEPTION_CHARS,
    MAX_STDOUT_CHARS,
    ExecResult,
    SandboxRejected,
    check_code,
)
from sufia.planner.sandbox_confine import Limits, seccomp_status
from sufia.planner.sandbox_server import fork_server

UNCONFINED_ENV = "SUFIA_ALLOW_UNCONFINED"
PERCEPTION_FUNCTIONS = frozenset({"detect_object", "verify_object"})


@dataclass(frozen=True)
class SandboxLimits:
    time_limit_s: float = DEFAULT_TIME_LIMIT_S  # the worker's own limit, a clean stop with output
    deadline_grace_s: float = 2.0  # then the evaluator kills it
    max_steps: int = DEFAULT_MAX_STEPS
    memory_bytes: int = 1 << 30
    cpu_seconds: int = 120
    api_calls_per_block: int = 500
    api_calls_per_trial: int = 2_000
    perception_calls_per_block: int = 40
    perception_calls_per_trial: int = 120
    waypoints_per_block: int = 5_000
    waypoints_per_trial: int = 20_000

    @classmethod
    def from_env(cls) -> SandboxLimits:
        """Defaults, with the time limit from SUFIA_CODE_TIME_LIMIT_S where it is set."""
        value = os.environ.get("SUFIA_CODE_TIME_LIMIT_S")
        if not value:
            return cls()
        try:
            seconds = float(value)
        except ValueError:
            raise UsageError(f"SUFIA_CODE_TIME_LIMIT_S must be a number of seconds, got {value!r}") from None
        if not 0 < seconds <= 600:
            raise UsageError(f"SUFIA_CODE_TIME_LIMIT_S must be in (0, 600], got {value!r}")
        return cls(time_limit_s=seconds, deadline_grace_s=min(2.0, seconds))


class ConfinementUnavailable(UsageError):
    """Untrusted code would run without the kernel's seccomp filter, and nobody opted out."""


def check_confinement(trusted: bool) -> str | None:
    """Raise ConfinementUnavailable when an untrusted model would run unconfined; returns a warning
    (or None) to show when it may."""
    available, why = seccomp_status()
    if available:
        return None
    if trusted:
        return f"seccomp is not available ({why}); the scripted planner's code runs without it"
    if os.environ.get(UNCONFINED_ENV) == "1":
        return f"seccomp is not available ({why}); running untrusted code without it because {UNCONFINED_ENV}=1"
    raise ConfinementUnavailable(
        f"seccomp is not available here ({why}), so the LLM's code cannot be confined; refusing to run an "
        f"untrusted model (set {UNCONFINED_ENV}=1 to run it anyway, at your own risk)"
    )


class _Counts:
    def __init__(self):
        self.calls = self.perception = self.waypoints = 0


class CodeWorker:
    """Runs a trial's code blocks in a confined worker process; see the module docstring."""

    def __init__(self, limits: SandboxLimits | None = None, *, require_seccomp: bool = True):
        self.limits = limits or SandboxLimits()
        self.require_seccomp = require_seccomp
        self._server = fork_server()
        self._pid: int | None = None
        self._sock: socket.socket | None = None
        self._pidfd: int | None = None
        self._blocks = 0  # in the current worker's namespace: names tracebacks "<block N>"
        self._trial = _Counts()
        self.workers_started = 0

    # ---- life cycle ------------------------------------------------------------------------
    def _start(self) -> None:
        ready = self._server.ready()
        use_seccomp = bool(ready.get("seccomp"))
        if self.require_seccomp and not use_seccomp:
            raise ConfinementUnavailable(f"seccomp is not available here ({ready.get('why')}); refusing to run untrusted code")
        limits = Limits(memory_bytes=self.limits.memory_bytes, cpu_seconds=self.limits.cpu_seconds)
        self._pid, self._sock = self._server.spawn(limits, use_seccomp)
        try:
            self._pidfd = os.pidfd_open(self._pid)
        except OSError:
            self._pidfd = None
        self.workers_started += 1
        hello = wire.receive(self._sock)
        if self.require_seccomp and not hello.get("confined"):
            why = hello.get("why")
            self._stop()
            raise ConfinementUnavailable(f"the code worker could not be confined ({why}); refusing to run untrusted code")

    def _stop(self) -> str:
        """End the worker (if any) and say how it ended."""
        if self._pid is None:
            return "not running"
        with contextlib.suppress(OSError):
            if self._pidfd is not None:
                signal.pidfd_send_signal(self._pidfd, signal.SIGKILL)
            else:  # no pidfd (Linux < 5.3): the pid is safe to signal, the server has not reaped it
                os.kill(self._pid, signal.SIGKILL)
        if self._pidfd is not None:
            os.close(self._pidfd)
        if self._sock is not None:
            self._sock.close()
        pid, self._pid, self._sock, self._pidfd = self._pid, None, None, None
        self._blocks = 0  # the next worker starts an empty namespace
        return self._server.reap(pid)

    def _ended(self) -> str:
        """How a worker that stopped answering ended (it is gone afterwards)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None
        pid, self._pid = self._pid, None
        self._blocks = 0  # the next worker starts an empty namespace
        return self._server.reap(pid) if pid is not None else "not running"

    def close(self) -> None:
        if self._pid is not None:
            self._stop()

    def __enter__(self) -> CodeWorker:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # ---- one block -------------------------------------------------------------------------
    def run(self, code: str, api: dict[str, Callable[..., Any]]) -> ExecResult:
        """Run one block: check it here, run it in the worker, answer its API calls."""
        started = time.perf_counter()
        self._blocks += 1
        filename = f"<block {self._blocks}>"
        try:
            check_code(code, filename)
        except SandboxRejected as rejected:
            return ExecResult(accepted=False, rejection=str(rejected), duration_s=time.perf_counter() - started)
        if self._pid is None:
            self._start()
        block = _Counts()
        printed: list[str] = []
        signal_raised: BaseException | None = None
        own_time_s = api_time_s = 0.0
        deadline_s = self.limits.time_limit_s + self.limits.deadline_grace_s
        assert self._sock is not None
        try:
            wire.send(self._sock, {"op": "run", "code": code, "filename": filename, "api": sorted(api),
                                   "max_steps": self.limits.max_steps, "time_limit_s": self.limits.time_limit_s})
            while True:
                waited = time.perf_counter()
                self._sock.settimeout(max(deadline_s - own_time_s, 0.001))
                try:
                    message = wire.receive(self._sock)
                finally:
                    own_time_s += time.perf_counter() - waited
                if message.get("op") == "done":
                    return self._finished(message.get("result"), signal_raised, started, api_time_s)
                if message.get("op") != "call":
                    raise wire.WireError("unexpected message")
                entered = time.perf_counter()
                reply, raised = self._answer(message, api, block, printed)
                api_time_s += time.perf_counter() - entered
                signal_raised = raised or signal_raised
                wire.send(self._sock, reply)
        except TimeoutError:
            how = self._stop()
            return self._lost(f"Stopped: the code ran past its deadline of {deadline_s:g} s (not counting API calls) "
                              f"and its worker process was ended ({how})", printed, started, api_time_s, "deadline")
        except (wire.WireError, OSError, KeyError, TypeError, ValueError, RecursionError) as error:  # a malformed message
            how = self._ended() if isinstance(error, wire.WireError) else self._stop()
            return self._lost(f"The code's worker process ended ({how})", printed, started, api_time_s, None)
        except KeyboardInterrupt as interrupt:  # Ctrl-C while the worker computed: the surgeon takes over
            self._stop()
            result = self._lost(None, printed, started, api_time_s, None)
            result.signal = interrupt
            return result

    def _answer(self, message: dict[str, Any], api: dict[str, Callable[..., Any]], block: _Counts,
                printed: list[str]) -> tuple[dict[str, Any], BaseException | None]:
        name = message["name"]
        function = api.get(name)
        if function is None:
            raise wire.WireError(f"call of an unknown function {name!r}")
        args = [wire.decode(value) for value in message["args"]]
        kwargs = {str(key): wire.decode(value) for key, value in dict(message["kwargs"]).items()}
        limit = self._count(name, args, kwargs, block)
        if limit is not None:
            return {"op": "reply", "signal": ["stop", limit]}, None
        output = io.StringIO()
        reply: dict[str, Any] = {"op": "reply"}
        raised: BaseException | None = None
        try:
            with contextlib.redirect_stdout(output):
                reply["value"] = wire.encode(function(*args, **kwargs))
        except SufiaError as error:  # ApiError: bad arguments, told to the LLM
            reply["error"] = [type(error).__name__, str(error)]
        except Exception as error:  # noqa: BLE001 - e.g. a TypeError for a wrong argument count
            reply["error"] = [type(error).__name__, str(error)]
        except BaseException as error:  # TransferControl, or Ctrl-C inside a simulator step
            raised = error
            kind = "KeyboardInterrupt" if isinstance(error, KeyboardInterrupt) else "TransferControl"
            reply["signal"] = [kind, str(error)]
        reply["printed"] = output.getvalue()
        printed.append(reply["printed"])
        return reply, raised

    def _count(self, name: str, args: list, kwargs: dict, block: _Counts) -> str | None:
        """Count the call against the limits; the limit it would pass, or None."""
        limits = self.limits
        waypoints = 0
        if name == "move_gripper":
            points = kwargs.get("waypoints", args[1] if len(args) > 1 else None)
            if isinstance(points, (list, tuple)) or (isinstance(points, np.ndarray) and points.ndim):
                waypoints = len(points)
        perception = 1 if name in PERCEPTION_FUNCTIONS else 0
        for counts, scope, calls, looks, points in (
            (block, "block", limits.api_calls_per_block, limits.perception_calls_per_block, limits.waypoints_per_block),
            (self._trial, "trial", limits.api_calls_per_trial, limits.perception_calls_per_trial, limits.waypoints_per_trial),
        ):
            if counts.calls + 1 > calls:
                return f"limit of {calls} API calls per {scope}"
            if counts.perception + perception > looks:
                return f"limit of {looks} detect_object/verify_object calls per {scope}"
            if counts.waypoints + waypoints > points:
                return f"limit of {points} waypoints per {scope}"
        for counts in (block, self._trial):
            counts.calls += 1
            counts.perception += perception
            counts.waypoints += waypoints
        return None

    def _finished(self, result: Any, signal_raised: BaseException | None, started: float, api_time_s: float) -> ExecResult:
        if not isinstance(result, dict):
            raise wire.WireError("a result that is not an object")
        stdout = _text(result.get("stdout")) or ""
        if len(stdout) > MAX_STDOUT_CHARS + 200:
            stdout = stdout[:MAX_STDOUT_CHARS] + f"\n[output truncated after {MAX_STDOUT_CHARS} characters]\n"
        exception = _text(result.get("exception"))
        if exception is not None and len(exception) > 8 * MAX_EXCEPTION_CHARS:
            exception = exception[: 8 * MAX_EXCEPTION_CHARS] + "\n[exception text cut]\n"
        # The worker may only report a signal the evaluator raised; its own word is not enough.
        signal_value = signal_raised if signal_raised is not None and result.get("signal") else None
        return ExecResult(
            accepted=bool(result.get("accepted")),
            rejection=_text(result.get("rejection")),
            stdout=stdout,
            exception=exception,
            duration_s=time.perf_counter() - started,
            steps=int(result.get("steps") or 0),
            api_time_s=api_time_s,
            stopped=_text(result.get("stopped")),
            signal=signal_value,
        )

    def _lost(self, why: str | None, printed: list[str], started: float, api_time_s: float, stopped: str | None) -> ExecResult:
        exception = None
        if why is not None:
            exception = f"{why}; variables from earlier blocks are lost, a fresh worker runs the next block.\n"
        return ExecResult(accepted=True, stdout="".join(printed)[:MAX_STDOUT_CHARS], exception=exception,
                          duration_s=time.perf_counter() - started, api_time_s=api_time_s, stopped=stopped)


class InProcessCode:
    """Today's in-process sandbox behind the CodeWorker interface: the baseline of
    bench/bench_sandbox.py, never used for a trial (it confines nothing)."""

    def __init__(self, limits: SandboxLimits | None = None, *, require_seccomp: bool = True):
        from sufia.planner.sandbox import new_namespace

        self.limits = limits or SandboxLimits()
        self.namespace = new_namespace()

    def run(self, code: str, api: dict[str, Callable[..., Any]]) -> ExecResult:
        from sufia.planner.sandbox import run_code

        return run_code(code, api, namespace=self.namespace, max_steps=self.limits.max_steps,
                        time_limit_s=self.limits.time_limit_s)

    def close(self) -> None:
        return None

    def __enter__(self) -> InProcessCode:
        return self

    def __exit__(self, *exc_info: object) -> None:
        return None


def _text(value: Any) -> str | None:
    if value is None:
        return None
    return wire.decode(str(value))
