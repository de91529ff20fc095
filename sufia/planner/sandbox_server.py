"""The fork server: a pre-imported interpreter that forks one code worker per trial, cheaply.

The evaluator starts it once per process (``python -m sufia.planner.sandbox_server FD``) with an
empty environment, in its own session (a terminal's Ctrl-C goes to the evaluator only), and talks
to it over a socket:

    {"op": "spawn", "limits": {...}, "seccomp": bool} -> {"pid"} plus the worker's socket (SCM_RIGHTS)
    {"op": "reap", "pid"}                               -> {"status": "exited with 0" | "killed by SIGSYS" ...}

Nothing secret ever enters this process: it was started with no environment, and it never runs
generated code itself (the warm-up below is the sandbox's own code). Each worker is forked from
it, confines itself (sufia.planner.sandbox_confine) and serves its trial's blocks.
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


def serve(control: socket.socket) -> None:
    """Answer spawn and reap requests until the evaluator closes the socket."""
    _warm_up()
    available, why = seccomp_status()
    if available:
        prepare_seccomp()  # pyseccomp loaded and the filter built before forking: a worker cannot open files
    empty_dir = tempfile.mkdtemp(prefix="sufia-worker-")
    os.chmod(empty_dir, 0o555)
    children: set[int] = set()
    try:
        wire.send(control, {"op": "ready", "seccomp": available, "why": why})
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
class ForkServer:
    """The evaluator's handle on its fork server; started on first use, stopped at exit."""

    def __init__(self):
        import subprocess

        ours, theirs = socket.socketpair()
        self._lock = threading.Lock()
        self._control = ours
        # No environment at all (the API keys stay here); a fixed hash seed makes set order
        # reproducible; one BLAS thread, since workers are forked from it.
        env = {"PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        self.process = subprocess.Popen(
            [sys.executable, "-m", "sufia.planner.sandbox_server", str(theirs.fileno())],
            pass_fds=[theirs.fileno()], env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            start_new_session=True, cwd="/",
        )
        theirs.close()
        self._ready: dict[str, Any] | None = None

    def ready(self) -> dict[str, Any]:
        """{"seccomp": bool, "why": str}, waiting for the warm-up once."""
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
        self._control.close()
        try:
            self.process.wait(timeout=5)
        except Exception:  # noqa: BLE001
            self.process.kill()


_server: ForkServer | None = None
_server_lock = threading.Lock()


def fork_server() -> ForkServer:
    """This process's fork server, started (not waited for) on first call."""
    global _server
    with _server_lock:
        if _server is None or _server.process.poll() is not None:
            _server = ForkServer()
            import atexit

            atexit.register(_server.close)
        return _server


def main() -> None:  # pragma: no cover - the server process
    die_with_parent()  # the evaluator gone: stop, and the workers with it
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    control = socket.socket(fileno=int(sys.argv[1]))
    with contextlib.suppress(OSError, wire.WireError):  # the evaluator went away: nothing to tell anyone
        serve(control)


if __name__ == "__main__":
    main()
