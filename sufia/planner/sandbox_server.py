"""The fork server: a pre-imported interpreter that forks one code worker per trial, cheaply.

The evaluator starts it once per process (``python -m sufia.planner.sandbox_server FD``) with an
empty environment, in its own session (a terminal's Ctrl-C goes to the evaluator only), and talks
to it over a socket:

    {"op": "spawn", "limits": {...}, "seccomp": bool} -> {"pid"} plus the worker's socket (SCM_RIGHTS)
    {"op": "reap", "pid"}                               -> {"status": "exited with 0" | "killed by SIGSYS" ...}

Nothing secret ever enters this process: it was started with no environment, and it never runs
generated code itself (the warm-up below is the sandbox's own code). Each worker is forked from
it, confines itself (sufia.planner.sandbox_confine) and serves its trial's blocks.

A pool of evaluator processes (sufia/cli/workers.py) shares one start: the pool's fork server
starts a *template* server (``... FD --template``, as empty of secrets as any server), before it
forks the pool's workers, and each worker's server is a fork of that template, already warm (a
fresh interpreter's imports and warm-up are ~0.16 CPU-s, a fork a few ms). A worker asks for its
server by sending one end of a new socket pair over the template's socket (SOCK_SEQPACKET: each
request is one message, whichever worker sends it); the clone serves that socket as above, and
ends when its evaluator closes it (or dies) or the template dies.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
from dataclasses import asdict
from typing import Any

from sufia.planner import sandbox_wire as wire
from sufia.planner import sandbox_worker
from sufia.planner.sandbox_confine import Limits, confine, die_with_parent, prepare_seccomp, seccomp_status

# Exercised once before forking, so that the lazy imports of numpy and of traceback formatting
# are done: a confined worker cannot open a module file.
_WARM_UP = """
import math
import numpy as np
from numpy.linalg import norm
a = np.array([[1.0, 2.0, 3.0], [0.5, -1.0, 2.0]])
b = np.linspace(0.0, 0.03, 4)
c = [a.mean(), a.sum(), a.std(), a.min(), a.max(), np.round(a, 3), np.clip(a, 0, 1), np.median(a)]
d = [np.argmin(a), np.argsort(b), np.cross(a[0], a[1]), np.dot(a[0], a[1]), norm(a[0]), np.linalg.inv(a[:, :2])]
e = [np.arctan2(1.0, 2.0), np.degrees(1.0), np.unique([1, 1, 2]), np.stack([b, b]), np.vstack([b, b]), np.fft.fft(b)]
f = [np.percentile(b, 50), np.isclose(b, 0.0), np.allclose(b, b), np.cumsum(b), np.diff(b), np.polyfit(b, b, 1)]
g = np.linalg.svd(np.eye(3)), np.linalg.eig(np.eye(2)), np.linalg.lstsq(np.eye(2), [1.0, 2.0], rcond=None)
text = f"{a!r} {a} {b[0]:.3f} {a.tolist()} {np.float64(1.5)} {np.int64(2)} {math.dist([0, 0], [1, 1]):.4f}"
text2 = "{:.2f} {}".format(1.0, sorted({3, 1, 2})) + str({"k": (1, 2.5)})
print(text, text2, np.array2string(a, precision=3), np.zeros(3, dtype=int), np.ones((2, 2)) @ np.ones(2))
with np.printoptions(precision=3):
    pass
def fail():
    return [1][2]
fail()
"""


def _warm_up() -> None:
    from sufia.planner.sandbox import run_code

    run_code(_WARM_UP, {})
    run_code("x = = 1", {})
    run_code("import numpy as np\nnp.zeros(3)[5]", {})


def _describe_status(status: int) -> str:
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        try:
            return f"killed by {signal.Signals(number).name}"
        except ValueError:
            return f"killed by signal {number}"
    return f"exited with {os.WEXITSTATUS(status)}"


def _prepare() -> tuple[bool, str]:
    """The warm-up, and the seccomp filter built where available: (available, why not)."""
    _warm_up()
    available, why = seccomp_status()
    if available:
        prepare_seccomp()  # pyseccomp loaded and the filter built before forking: a worker cannot open files
    return available, why


def serve(control: socket.socket, prepared: tuple[bool, str] | None = None) -> None:
    """Answer spawn and reap requests until the evaluator closes the socket. ``prepared``: the
    template's _prepare(), done before this clone was forked."""
    available, why = prepared or _prepare()
    empty_dir = tempfile.mkdtemp(prefix="sufia-worker-")
    os.chmod(empty_dir, 0o555)
    children: set[int] = set()
    try:
        wire.send(control, {"op": "ready", "seccomp": available, "why": why, "pid": os.getpid()})
        while True:
            try:
                request = wire.receive(control)
            except (wire.WireError, OSError):
                return
            if request.get("op") == "spawn":
                pid, parent_end = _spawn(control, empty_dir, Limits(**request["limits"]), bool(request["seccomp"]))
                children.add(pid)
                data = wire.frame({"op": "spawned", "pid": pid})
                socket.send_fds(control, [data], [parent_end.fileno()])
                parent_end.close()
            elif request.get("op") == "reap":
                pid = int(request["pid"])
                status = "unknown"
                if pid in children:
                    children.discard(pid)
                    status = _describe_status(os.waitpid(pid, 0)[1])
                wire.send(control, {"op": "reaped", "status": status})
            else:
                return
    finally:
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except OSError:
                pass
        shutil.rmtree(empty_dir, ignore_errors=True)


def serve_clones(requests: socket.socket) -> None:
    """The template: a server forked for each socket an evaluator sends, until the socket closes."""
    prepared = _prepare()
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # the kernel reaps ended clones
    while True:
        try:
            _data, fds, _flags, _address = socket.recv_fds(requests, 16, 1)
        except OSError:
            return
        if not fds:  # every process that could ask is gone
            return
        pid = os.fork()
        if pid == 0:  # the clone
            status = 0
            try:
                requests.close()
                signal.signal(signal.SIGCHLD, signal.SIG_DFL)  # it waits for its own code workers
                die_with_parent()  # the template gone (the pool's fork server gone): stop
                with contextlib.suppress(OSError, wire.WireError):
                    serve(socket.socket(fileno=fds[0]), prepared)
            except BaseException:  # noqa: BLE001 - a clone never returns into the template's loop
                status = 1
            finally:
                os._exit(status)
        os.close(fds[0])


def _spawn(control: socket.socket, empty_dir: str, limits: Limits, use_seccomp: bool) -> tuple[int, socket.socket]:
    parent_end, child_end = socket.socketpair()
    pid = os.fork()
    if pid == 0:  # the worker
        status = 0
        try:
            control.close()
            parent_end.close()
            why = confine(child_end.fileno(), empty_dir, limits, use_seccomp)
            wire.send(child_end, {"op": "ready", "confined": why is None, "why": why or ""})
            sandbox_worker.serve(child_end)
        except BaseException:  # noqa: BLE001 - a worker never returns into the server's loop
            status = 1
        finally:
            os._exit(status)
    child_end.close()
    return pid, parent_end


# ---- the evaluator's side ------------------------------------------------------------------
_SERVER_ENV = {"PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""No environment at all (the API keys stay with the evaluator); a fixed hash seed makes set order
reproducible; one BLAS thread, since workers are forked from it."""


def _start_server_process(fd: int, *arguments: str):
    import subprocess

    return subprocess.Popen(
        [sys.executable, "-m", "sufia.planner.sandbox_server", str(fd), *arguments],
        pass_fds=[fd], env=dict(_SERVER_ENV), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        start_new_session=True, cwd="/",
    )


class ForkServer:
    """The evaluator's handle on its fork server, stopped at exit: a process started on first use, or
    (``control`` given) a clone of the pool's template serving that socket."""

    def __init__(self, control: socket.socket | None = None):
        self._lock = threading.Lock()
        self.owner = os.getpid()
        self.process = None
        if control is None:
            ours, theirs = socket.socketpair()
            self.process = _start_server_process(theirs.fileno())
            theirs.close()
            control = ours
        self._control = control
        self._ready: dict[str, Any] | None = None

    @property
    def pid(self) -> int:
        """The server's process id (a clone says it when ready)."""
        return self.process.pid if self.process is not None else int(self.ready()["pid"])

    def alive(self) -> bool:
        if self.owner != os.getpid():  # inherited through a fork: the socket is its parent's
            return False
        if self.process is not None:
            return self.process.poll() is None
        try:
            os.kill(self.pid, 0)  # the template reaps its clones at once: a dead one's pid is gone
        except (OSError, wire.WireError):
            return False
        return True

    def ready(self) -> dict[str, Any]:
        """{"seccomp": bool, "why": str, "pid": int}, waiting for the warm-up once."""
        with self._lock:
            if self._ready is None:
                self._ready = wire.receive(self._control)
            return self._ready

    def spawn(self, limits: Limits, use_seccomp: bool) -> tuple[int, socket.socket]:
        self.ready()
        with self._lock:
            wire.send(self._control, {"op": "spawn", "limits": asdict(limits), "seccomp": use_seccomp})
            data, fds, _flags, _address = socket.recv_fds(self._control, 4096, 1)
            if not fds:
                raise wire.WireError("the fork server sent no worker socket")
            message = wire.decode_frame(data)
            return int(message["pid"]), socket.socket(fileno=fds[0])

    def reap(self, pid: int) -> str:
        with self._lock:
            wire.send(self._control, {"op": "reap", "pid": pid})
            return str(wire.receive(self._control).get("status"))

    def close(self) -> None:
        self._control.close()  # a server ends when its socket closes
        if self.process is None:
            return
        try:
            self.process.wait(timeout=5)
        except Exception:  # noqa: BLE001
            self.process.kill()


_server: ForkServer | None = None
_server_lock = threading.Lock()
_template: socket.socket | None = None
"""The pool's template server's request socket, in the pool's fork server and the workers it forks."""
_template_process = None  # kept, so that it is never left to subprocess's list of unwaited children


def start_template() -> None:
    """In the worker pool's fork server, before it forks a worker: start the template server whose
    clones the workers' fork_server() returns. Not waited for: it warms up while the pool starts."""
    global _template, _template_process
    if _template is not None:
        return
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    _template_process = _start_server_process(theirs.fileno(), "--template")
    theirs.close()
    _template = ours


def _clone() -> ForkServer | None:
    """A clone of the pool's template serving a new socket, or None without a template (or if it is gone)."""
    if _template is None:
        return None
    ours, theirs = socket.socketpair()
    try:
        socket.send_fds(_template, [b"clone"], [theirs.fileno()])
    except OSError:
        ours.close()
        return None
    finally:
        theirs.close()
    return ForkServer(ours)


def fork_server() -> ForkServer:
    """This process's fork server, started (not waited for) on first call: a clone of the pool's
    template in a pool worker, else a process of its own."""
    global _server
    with _server_lock:
        if _server is None or not _server.alive():
            _server = _clone() or ForkServer()
            import atexit

            atexit.register(_server.close)
        return _server


def main() -> None:  # pragma: no cover - the server process
    die_with_parent()  # the evaluator (the template: the pool's fork server) gone: stop, and the workers with it
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    control = socket.socket(fileno=int(sys.argv[1]))
    if sys.argv[2:] == ["--template"]:
        serve_clones(control)
        return
    with contextlib.suppress(OSError, wire.WireError):  # the evaluator went away: nothing to tell anyone
        serve(control)


if __name__ == "__main__":
    main()
