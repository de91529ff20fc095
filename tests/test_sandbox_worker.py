"""The code worker against the in-process sandbox: the same code gives the same text (so recorded
trials replay bit for bit), API values keep their types across the pipe, and a worker that dies
or runs past its deadline is replaced, with the LLM told."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from terminal_signals import sigint_raises

from sufia.errors import SufiaError
from sufia.planner.sandbox import new_namespace, run_code
from sufia.planner.sandbox_confine import seccomp_status
from sufia.planner.sandbox_process import CodeWorker, SandboxLimits


class ApiError(SufiaError):
    pass


def _api(seen: list):
    def detect_object(name):
        print(f"detect_object('{name}'): 1 instance\n  position [0.0100, 0.0200, 0.0010]")

    def move_gripper(robot, waypoints):
        seen.append((robot, waypoints))
        if robot not in (0, 1):
            raise ApiError(f"robot {robot} does not exist in this task")

    def verify_object(name, expected_position, tolerance=0.005):
        seen.append((name, expected_position, tolerance))
        return True

    return {"detect_object": detect_object, "move_gripper": move_gripper, "verify_object": verify_object}


BLOCKS = [
    "import numpy as np\nimport math\nh = 0.03\ndetect_object('needle')\nprint(np.linspace(0, h, 4), math.pi)",
    "p = np.array([0.01, 0.02, h])\nmove_gripper(0, [p, (0.01, 0.02, 0.001), [np.float64(0.01), 0.0, 0.01, 1.5]])",
    "ok = verify_object('needle', p, tolerance=np.float32(0.01))\nprint(ok, ok is True)",
    "def go(robot):\n    move_gripper(robot, [[0, 0, 0.01]])\ngo(3)",
    "print({'a': 1, 'b': [1, 2]}, sorted({3, 1, 2}), f'{h:.4f}', '{:>6}|'.format('x'))\nx = [1][2]",
    "print(undefined_name)",
    "move_gripper(0)",
    "y = 1 / 0",
]


def test_the_worker_gives_the_same_text_as_the_in_process_sandbox_and_api_values_keep_their_types():
    in_process_seen, worker_seen = [], []
    namespace = new_namespace()
    expected = [run_code(code, _api(in_process_seen), namespace=namespace) for code in BLOCKS]
    with CodeWorker(require_seccomp=seccomp_status()[0]) as worker:
        got = [worker.run(code, _api(worker_seen)) for code in BLOCKS]
    for code, want, have in zip(BLOCKS, expected, got):
        assert (have.accepted, have.rejection, have.stdout, have.exception) == (
            want.accepted, want.rejection, want.stdout, want.exception), code
    assert len(worker_seen) == len(in_process_seen)
    for mine, theirs in zip(worker_seen, in_process_seen):
        assert repr(mine) == repr(theirs)  # tuples stay tuples, np.float64 stays np.float64, arrays stay arrays
    moved = worker_seen[0][1]
    assert isinstance(moved[0], np.ndarray) and isinstance(moved[1], tuple) and isinstance(moved[2][0], np.float64)
    assert isinstance(worker_seen[1][2], np.float32)


def test_a_worker_killed_mid_block_is_reported_and_a_fresh_one_continues():
    with CodeWorker(SandboxLimits(max_steps=10**12), require_seccomp=seccomp_status()[0]) as worker:
        assert worker.run("kept = 1", {}).ok
        first_pid = worker._pid
        threading.Timer(0.5, lambda: os.kill(first_pid, signal.SIGKILL)).start()
        died = worker.run("while True:\n    pass", {})
        assert "worker process ended (killed by SIGKILL)" in died.exception and "variables from earlier blocks are lost" in died.exception
        after = worker.run("print(kept)", {})
        assert worker._pid != first_pid and "NameError: name 'kept' is not defined" in after.exception
        assert '"<block 1>"' in after.exception  # a fresh namespace numbers its blocks anew
        assert worker.workers_started == 2


def test_a_single_c_call_is_ended_by_the_deadline():
    limits = SandboxLimits(time_limit_s=0.5, deadline_grace_s=0.5)
    with CodeWorker(limits, require_seccomp=seccomp_status()[0]) as worker:
        started = time.perf_counter()
        result = worker.run("import math\nx = math.factorial(10**8)", {})
        assert time.perf_counter() - started < 5
        assert result.stopped == "deadline" and "deadline of 1 s" in result.exception
        assert worker.run("print('alive')", {}).stdout == "alive\n"


@pytest.mark.parametrize(("limits", "code", "message"), [
    (SandboxLimits(api_calls_per_block=3), "for i in range(10):\n    move_gripper(0, [[0, 0, 0.01]])",
     "limit of 3 API calls per block"),
    (SandboxLimits(waypoints_per_trial=50), "move_gripper(0, [[0, 0, 0.01]] * 30)\nmove_gripper(0, [[0, 0, 0.01]] * 30)",
     "limit of 50 waypoints per trial"),
])
def test_api_limits_end_the_block_and_cannot_be_caught(limits, code, message):
    seen: list = []
    guarded = "try:\n" + "".join(f"    {line}\n" for line in code.splitlines()) + "except:\n    print('swallowed')"
    with CodeWorker(limits, require_seccomp=seccomp_status()[0]) as worker:
        result = worker.run(guarded, _api(seen))
    assert message in result.exception and "swallowed" not in result.stdout


def test_what_a_worker_sends_is_read_as_plain_data_only():
    """The evaluator's reader refuses oversized, deeply nested and non-object messages, and
    values decode to plain numbers, strings, tuples, numeric arrays or an inert repr."""
    import json
    import socket
    import struct

    from sufia.planner import sandbox_wire as wire

    ours, theirs = socket.socketpair()
    with ours, theirs:
        for payload in (b"[" * 100_000 + b"]" * 100_000, b"[1, 2]", b"not json"):
            theirs.sendall(struct.pack("!I", len(payload)) + payload)
            with pytest.raises(wire.WireError):
                wire.receive(ours)
        theirs.sendall(struct.pack("!I", wire.MAX_MESSAGE_BYTES + 1))
        with pytest.raises(wire.WireError, match="over the limit"):
            wire.receive(ours)
    opaque = wire.decode(json.loads(json.dumps(wire.encode(lambda: 0))))
    assert isinstance(opaque, wire.Opaque) and repr(opaque).startswith("<function")
    with pytest.raises(wire.WireError):
        wire.decode({"t": "ndarray", "dtype": "O", "shape": [1], "v": [0]})
    assert wire.decode({"t": "dict", "v": {"k\ud800": "v\ud800"}}) == {"k\\ud800": "v\\ud800"}


def test_ctrl_c_while_the_worker_computes_is_the_blocks_signal_and_the_host_goes_on():
    with sigint_raises(), CodeWorker(SandboxLimits(max_steps=10**12), require_seccomp=seccomp_status()[0]) as worker:
        assert worker.run("print('before')", {}).ok
        threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        result = worker.run("while True:\n    pass", {})
        assert isinstance(result.signal, KeyboardInterrupt) and result.exception is None
        assert worker.run("print('after')", {}).stdout == "after\n"  # a fresh worker
