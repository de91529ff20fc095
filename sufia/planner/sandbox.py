"""Check and run one block of the LLM's code against the API library (inside the code worker).

This module is what runs *inside* the confined worker process (sufia.planner.sandbox_worker);
the evaluator's side is sufia.planner.sandbox_process, and the kernel confinement that is the
real boundary is sufia.planner.sandbox_confine. Here are the first lines, each catching what the
one before cannot:

1. :func:`check_code` (sufia.planner.sandbox_policy): a syntax-tree check before anything runs:
   imports only from math/numpy, no dunder names or attributes, no exec/eval/open/getattr...,
   no frame or file attributes, no classes or async code; then a compile, so errors only the
   compiler sees (a top-level ``return``, a late ``global``) are refusals too.
2. Restricted globals (sufia.planner.sandbox_modules): safe builtins, ``print`` captured,
   math and an allow-listed numpy as read-only proxies, ``**``/``*``/``range`` guarded against
   huge results, and every ``.format``/``.format_map``/``format()`` checked at run time.
3. A budget: the checked syntax tree is rewritten so that every loop iteration, function call
   and comprehension item of the LLM's code counts one step (deterministic: the same code stops
   at the same step on every machine), and a wall-clock limit backs it up. Time spent inside API
   calls (which step the simulator) counts against neither. What a single C call does is bounded
   by the worker's rlimits and the evaluator's deadline, which kills the worker.
   (``sys.settrace`` was tried first: CPython unsets the tracer when it raises, so a bare
   ``except:`` inside ``while True`` escaped it.)

A rejected block and a raised exception both come back as text for the LLM; a traceback is
trimmed to the lines of the LLM's own code and an exception's message is cut at
MAX_EXCEPTION_CHARS. Variables persist across the blocks of one trial through ``namespace``.
Stdout is captured with ``contextlib.redirect_stdout``: one block at a time per process.
"""

from __future__ import annotations

import ast
import contextlib
import functools
import io
import resource
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from sufia.planner.sandbox_modules import (
    CHECK_HOOK,
    FORMAT_HOOK,
    MUL_HOOK,
    POW_HOOK,
    SAFE_MATH,
    SAFE_NUMPY,
    TICK_HOOK,
    restricted_builtins,
)
from sufia.planner.sandbox_policy import SandboxRejected, check_code
from sufia.text_safety import escape_surrogates

if TYPE_CHECKING:
    from sufia.records import CodeBlock

__all__ = [
    "DEFAULT_MAX_STEPS",
    "DEFAULT_MEMORY_LIMIT_MB",
    "DEFAULT_TIME_LIMIT_S",
    "ExecResult",
    "SandboxRejected",
    "check_code",
    "new_namespace",
    "run_code",
]

DEFAULT_MAX_STEPS = 1_000_000
DEFAULT_TIME_LIMIT_S = 10.0
DEFAULT_MEMORY_LIMIT_MB = 2048.0
MAX_STDOUT_CHARS = 20_000
MAX_EXCEPTION_CHARS = 2_000  # of the exception's message; a 10 MB message must not reach the LLM
MAX_TRACEBACK_FRAMES = 20


class BudgetExceeded(BaseException):
    """Raised inside the LLM's code when the budget is spent.

    A BaseException, so ``except Exception`` does not swallow it; and every except and finally
    block of the code re-raises it on entry (see _Budget.check), so a bare ``except:`` cannot
    either.
    """


@dataclass
class ExecResult:
    """What happened when one code block ran (sufia.planner.feedback words what the LLM gets back)."""

    accepted: bool
    rejection: str | None = None
    stdout: str = ""
    exception: str | None = None
    duration_s: float = 0.0
    steps: int = 0
    api_time_s: float = 0.0
    stopped: str | None = None  # why the budget stopped the code, if it did
    signal: BaseException | None = None  # KeyboardInterrupt or an API control-flow signal

    def raise_signal(self) -> None:
        """Re-raise the signal that cut the block short, if any (after recording the result)."""
        if self.signal is not None:
            raise self.signal

    @property
    def ok(self) -> bool:
        return self.accepted and self.exception is None

    def to_record(self, code: str, *, call_index: int, block_index: int, sim_time_s: float = 0.0,
                  wall_time_s: float = 0.0) -> CodeBlock:
        """The /sufia/code record of this block (made in the evaluator: the records' pydantic models stay out
        of the code sandbox's server, which imports this module and starts once per evaluator process)."""
        from sufia.records import CodeBlock

        return CodeBlock(
            call_index=call_index,
            block_index=block_index,
            code=escape_surrogates(code),
            accepted=self.accepted,
            rejection=None if self.rejection is None else escape_surrogates(self.rejection),
            stdout=escape_surrogates(self.stdout),
            exception=(None if self.exception is None else escape_surrogates(self.exception))
            if self.signal is None else f"interrupted by {type(self.signal).__name__}",
            duration_s=self.duration_s,
            sim_time_s=sim_time_s,
            wall_time_s=wall_time_s,
        )


SOURCES_KEY = "__sufia_sources__"  # block name -> code, for tracebacks (unreachable: a dunder)


def new_namespace() -> dict[str, Any]:
    """A fresh namespace for one trial: math and numpy (as np) already imported."""
    return {"__name__": "__main__", "math": SAFE_MATH, "np": SAFE_NUMPY, "numpy": SAFE_NUMPY, SOURCES_KEY: {}}


def run_code(
    code: str,
    api: dict[str, Callable[..., Any]],
    *,
    namespace: dict[str, Any] | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    time_limit_s: float = DEFAULT_TIME_LIMIT_S,
    memory_limit_mb: float = DEFAULT_MEMORY_LIMIT_MB,
    filename: str | None = None,
) -> ExecResult:
    """Check ``code`` and, if it passes, run it with ``api`` bound as global functions.

    ``namespace`` (from :func:`new_namespace`) carries variables from block to block; the API
    functions are bound into it again on every call, so code that overwrote one gets it back.
    Exceptions (``Exception`` subclasses) raised by the API functions, e.g. for bad arguments,
    reach the code like any other and come back in ``exception`` if the code does not handle
    them. A ``BaseException`` that is not an ``Exception`` (KeyboardInterrupt: the surgeon takes
    over; or a control-flow signal an API function raises to end the block) cannot be caught by
    the code, not even by a bare ``except:``; it ends the block and is returned in ``signal``
    with everything printed so far, so the caller records the block and then calls
    ``result.raise_signal()`` or handles it. run_code itself does not raise for the code's sake.

    Tracebacks name the block as ``filename`` (default ``<block N>``, N counting the blocks run
    in this namespace), so an error inside a function defined in an earlier block shows that
    block's line.
    """
    started = time.perf_counter()
    if namespace is None:
        namespace = new_namespace()
    else:
        for name, value in new_namespace().items():
            namespace.setdefault(name, value)
    sources: dict[str, str] = namespace[SOURCES_KEY]
    filename = filename or f"<block {len(sources) + 1}>"
    sources[filename] = code
    try:
        tree = check_code(code, filename)
    except SandboxRejected as rejected:
        return ExecResult(accepted=False, rejection=str(rejected), duration_s=time.perf_counter() - started)

    try:
        compiled = compile(ast.fix_missing_locations(_Instrument().visit(tree)), filename, "exec")
    except (SyntaxError, ValueError) as error:  # compile-stage errors: top-level return, bad global...
        return ExecResult(accepted=False, rejection=_syntax_rejection(error), duration_s=time.perf_counter() - started)
    output = _CappedOutput()
    budget = _Budget(max_steps, time_limit_s, memory_limit_mb)
    namespace.update({name: budget.wrap_api(function) for name, function in api.items()})
    sandbox_builtins = restricted_builtins(_captured_print(output))
    sandbox_builtins.update({TICK_HOOK: budget.tick, CHECK_HOOK: budget.check})
    namespace["__builtins__"] = sandbox_builtins

    exception, signal = None, None
    with contextlib.redirect_stdout(output):
        try:
            exec(compiled, namespace)
        except BudgetExceeded:
            exception = f"Stopped: the code exceeded its {budget.stopped}; check for endless loops or huge data."
        except Exception as error:  # the LLM's error, reported back to it
            exception = _trimmed_traceback(error, sources)
        except BaseException as error:  # Ctrl-C, or an API signal such as a transfer of control
            signal = error
    return ExecResult(
        accepted=True,
        stdout=output.text(),
        exception=exception,
        duration_s=time.perf_counter() - started,
        steps=budget.steps,
        api_time_s=budget.api_time_s,
        stopped=budget.stopped,
        signal=signal,
    )


def _syntax_rejection(error: Exception) -> str:
    if isinstance(error, SyntaxError):
        return str(SandboxRejected(f"SyntaxError: {error.msg}; the code did not run", error.lineno))
    return f"the code could not be compiled: {error}"


class _Budget:
    """Counts steps (loop iterations and function calls of the LLM's code) and watches a wall
    clock that excludes the time spent inside API calls."""

    CLOCK_EVERY_STEPS = 1024  # a multiple of MEMORY_EVERY_STEPS: looks happen at multiples of 64
    MEMORY_EVERY_STEPS = 64

    def __init__(self, max_steps: int, time_limit_s: float, memory_limit_mb: float):
        self.max_steps, self.time_limit_s, self.memory_limit_mb = max_steps, time_limit_s, memory_limit_mb
        self.steps = 0
        self.api_time_s = 0.0
        self.stopped: str | None = None
        self._started = time.perf_counter()
        self._rss_at_start_mb = _rss_mb()
        self._next_look = min(self.MEMORY_EVERY_STEPS, max_steps + 1)

    def tick(self) -> bool:
        """Called by the rewritten code at every loop iteration and function entry (hot path:
        one increment and one comparison; the limits are looked at every few steps)."""
        self.steps += 1
        if self.steps >= self._next_look:
            self._look()
        return True

    def _look(self) -> None:
        if self.stopped is None:
            if self.steps > self.max_steps:
                self.stopped = f"step budget ({self.max_steps} loop iterations and function calls)"
            elif self.steps % self.CLOCK_EVERY_STEPS == 0 and self._own_time() > self.time_limit_s:
                self.stopped = f"time limit ({self.time_limit_s:g} s, not counting API calls)"
            elif self._memory_growth_mb() > self.memory_limit_mb:
                self.stopped = f"memory limit ({self.memory_limit_mb:g} MB more than when it started)"
        if self.stopped is not None:
            self.steps = min(self.steps, self.max_steps + 1)
            self._next_look = 0  # every later step raises again
            raise BudgetExceeded(self.stopped)
        self._next_look = min(self.steps + self.MEMORY_EVERY_STEPS, self.max_steps + 1)

    def check(self) -> None:
        """Called at the start of every except and finally block: a BaseException that is not an
        Exception (the budget stop, Ctrl-C, an API signal) is raised again, so the code cannot
        swallow it with a bare ``except:`` or a ``finally: continue``."""
        if self.stopped is not None:
            raise BudgetExceeded(self.stopped)
        handled = sys.exc_info()[1]
        if handled is not None and not isinstance(handled, Exception):
            raise handled

    def _memory_growth_mb(self) -> float:
        return _rss_mb() - self._rss_at_start_mb

    def _own_time(self) -> float:
        return time.perf_counter() - self._started - self.api_time_s

    def wrap_api(self, function: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(function)
        def api_call(*args, **kwargs):
            entered = time.perf_counter()
            try:
                return function(*args, **kwargs)
            except BudgetExceeded as stop:  # the evaluator refused the call: a limit was reached
                if self.stopped is None:
                    self.stopped = str(stop)
                raise
            finally:
                self.api_time_s += time.perf_counter() - entered

        return api_call


_PAGE_MB = resource.getpagesize() / 2**20


_statm_readable = True  # False in a confined worker, which may not open files


def _rss_mb() -> float:
    """Current resident memory of the process (Linux /proc; elsewhere the peak, which only grows)."""
    global _statm_readable
    if _statm_readable:
        try:
            with open("/proc/self/statm", "rb") as statm:
                return int(statm.read().split()[1]) * _PAGE_MB
        except (OSError, IndexError, ValueError):
            _statm_readable = False
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _hook(name: str) -> ast.Call:
    return ast.Call(func=ast.Name(id=name, ctx=ast.Load()), args=[], keywords=[])


class _Instrument(ast.NodeTransformer):
    """Insert the budget hooks and route ``**`` and ``*`` through their guarded versions.

    Hook names start with a double underscore, which the policy forbids in the LLM's code, so
    the code can neither call nor rebind them.
    """

    def visit_Attribute(self, node: ast.Attribute) -> ast.AST:
        self.generic_visit(node)
        if node.attr not in ("format", "format_map") or not isinstance(node.ctx, ast.Load):
            return node
        return ast.Call(func=ast.Name(id=FORMAT_HOOK, ctx=ast.Load()), args=[node.value, ast.Constant(node.attr)],
                        keywords=[])

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        hook = {ast.Pow: POW_HOOK, ast.Mult: MUL_HOOK}.get(type(node.op))
        if hook is None:
            return node
        return ast.Call(func=ast.Name(id=hook, ctx=ast.Load()), args=[node.left, node.right], keywords=[])

    def _tick_body(self, node):
        self.generic_visit(node)
        node.body.insert(0, ast.Expr(_hook(TICK_HOOK)))
        return node

    visit_For = visit_While = visit_FunctionDef = _tick_body

    def visit_Lambda(self, node: ast.Lambda) -> ast.AST:
        self.generic_visit(node)
        node.body = ast.BoolOp(op=ast.And(), values=[_hook(TICK_HOOK), node.body])
        return node

    def visit_comprehension(self, node: ast.comprehension) -> ast.AST:
        self.generic_visit(node)
        node.ifs.insert(0, _hook(TICK_HOOK))
        return node

    def visit_ExceptHandler(self, node: ast.ExceptHandler) -> ast.AST:
        self.generic_visit(node)
        node.body.insert(0, ast.Expr(_hook(CHECK_HOOK)))
        return node

    def visit_Try(self, node: ast.Try | ast.TryStar) -> ast.AST:
        self.generic_visit(node)
        if node.finalbody:
            node.finalbody.insert(0, ast.Expr(_hook(CHECK_HOOK)))
        return node

    visit_TryStar = visit_Try


class _CappedOutput(io.StringIO):
    """Captured stdout, cut at MAX_STDOUT_CHARS so a chatty loop cannot flood the LLM's context."""

    def __init__(self):
        super().__init__()
        self.truncated = False

    def write(self, text: str) -> int:
        room = MAX_STDOUT_CHARS - self.tell()
        if room <= 0:
            self.truncated = True
            return len(text)
        if len(text) > room:
            self.truncated = True
            text = text[:room]
        return super().write(text)

    def text(self) -> str:
        value = self.getvalue()
        if self.truncated:
            value += f"\n[output truncated after {MAX_STDOUT_CHARS} characters]\n"
        return value


def _captured_print(output: _CappedOutput) -> Callable[..., None]:
    def sandbox_print(*values: Any, sep: str | None = " ", end: str | None = "\n", **_ignored: Any) -> None:
        # file= and flush= are ignored: everything printed goes to the LLM.
        output.write((" " if sep is None else str(sep)).join(str(v) for v in values))
        output.write("\n" if end is None else str(end))

    return sandbox_print


def _trimmed_traceback(error: BaseException, sources: dict[str, str]) -> str:
    """Traceback showing only the LLM's own lines (with their source), then the error itself."""
    frames = []
    for summary in traceback.extract_tb(error.__traceback__):
        if summary.filename not in sources:
            continue
        source_lines = sources[summary.filename].splitlines()
        number = summary.lineno or 0
        line = source_lines[number - 1].strip() if 0 < number <= len(source_lines) else ""
        frames.append(traceback.FrameSummary(summary.filename, number, summary.name, line=line))
    text = "Traceback (most recent call last):\n" if frames else ""
    # StackSummary.format folds repeated frames ("[Previous line repeated 990 more times]").
    text += "".join(traceback.StackSummary.from_list(frames[-MAX_TRACEBACK_FRAMES:]).format())
    message = str(error)
    if len(message) > MAX_EXCEPTION_CHARS:
        message = message[:MAX_EXCEPTION_CHARS] + f" [message cut after {MAX_EXCEPTION_CHARS} characters]"
    text += f"{type(error).__name__}: {message}\n" if message else f"{type(error).__name__}\n"
    return text
