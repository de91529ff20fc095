"""The kernel layer by itself, by effect: a process that confined itself cannot write or read
files, connect, fork or exec, and has no environment; a real code worker is in seccomp filter
mode with one descriptor and no environment; and without seccomp, untrusted models are refused
unless the user opts out."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sufia.planner.sandbox_confine import seccomp_status

pytestmark = pytest.mark.skipif(not seccomp_status()[0], reason=f"no seccomp here: {seccomp_status()[1]}")

ATTEMPTS = textwrap.dedent("""
    import json, os, socket, sys
    from sufia.planner.sandbox_confine import Limits, confine

    fd, target, port, empty = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]
    sock = socket.socket(fileno=fd)
    results = {"confined": confine(fd, empty, Limits(), True)}

    def attempt(name, action):
        try:
            results[name] = repr(action())
        except BaseException as error:
            results[name] = f"{type(error).__name__}: {error}"

    attempt("write", lambda: open(target, "w").write("owned"))
    attempt("read", lambda: open("/proc/self/environ", "rb").read())
    attempt("connect", lambda: socket.socket().connect(("127.0.0.1", port)))
    attempt("fork", lambda: os._exit(0) if os.fork() == 0 else "forked")
    attempt("environ", lambda: dict(os.environ))
    attempt("compute", lambda: sum(i * i for i in range(10000)))
    sock.sendall(json.dumps(results).encode() + b"\\n")
    os.execv("/bin/true", ["true"])  # the filter kills the process here
""")


def test_a_confined_process_cannot_touch_files_network_or_processes(tmp_path):
    target = tmp_path / "owned.txt"
    empty = tmp_path / "empty"
    empty.mkdir()
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.5)
    ours, theirs = socket.socketpair()
    env = {**os.environ, "SUFIA_CANARY_SECRET": "canary-in-env"}
    child = subprocess.Popen([sys.executable, "-c", ATTEMPTS, str(theirs.fileno()), str(target),
                              str(listener.getsockname()[1]), str(empty)], pass_fds=[theirs.fileno()], env=env)
    theirs.close()
    ours.settimeout(60)
    report = json.loads(ours.makefile().readline())
    assert child.wait(timeout=60) == -signal.SIGSYS  # execve: killed by the filter
    with pytest.raises(TimeoutError):
        listener.accept()  # nobody connected
    listener.close()
    assert report["confined"] is None
    assert not target.exists()
    assert report["write"].startswith("PermissionError") and report["read"].startswith("PermissionError")
    assert report["connect"].startswith("PermissionError") and report["fork"].startswith("PermissionError")
    assert report["environ"] == "{}" and report["compute"] == repr(sum(i * i for i in range(10000)))


def test_a_code_worker_runs_in_seccomp_mode_with_one_descriptor_and_no_environment():
    from sufia.planner.sandbox_process import CodeWorker

    os.environ["SUFIA_CANARY_SECRET"] = "canary-in-env"
    try:
        with CodeWorker() as worker:
            result = worker.run("x = 1\nprint(x + 1)", {})
            assert result.ok and result.stdout == "2\n"
            pid = worker._pid
            status = Path(f"/proc/{pid}/status").read_text()
            assert "\nSeccomp:\t2\n" in status  # filter mode
            assert len(os.listdir(f"/proc/{pid}/fd")) == 1
            # The environment it started with is the fork server's: fixed settings, none of ours.
            started_with = Path(f"/proc/{pid}/environ").read_bytes()
            assert b"canary-in-env" not in started_with
            assert {item.split(b"=")[0] for item in started_with.split(b"\0") if item} <= {
                b"PYTHONHASHSEED", b"OPENBLAS_NUM_THREADS", b"OMP_NUM_THREADS", b"MKL_NUM_THREADS"}
            limits = Path(f"/proc/{pid}/limits").read_text()
            assert any(line.startswith("Max processes") and line.split()[2] == "0" for line in limits.splitlines())
            assert any(line.startswith("Max file size") and line.split()[3] == "0" for line in limits.splitlines())
            assert worker.run("print(x)", {}).stdout == "1\n"  # the namespace persists across blocks
    finally:
        del os.environ["SUFIA_CANARY_SECRET"]


def test_without_seccomp_untrusted_models_are_refused_unless_the_user_opts_out(tmp_path):
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "pyseccomp.py").write_text("raise ImportError('libseccomp hidden by the test')\n")
    registry = tmp_path / "models.toml"
    registry.write_text('[models.remote]\nprovider = "openai"\nbase_url = "http://127.0.0.1:9/v1"\nmodel_id = "x"\n'
                        'max_attempts = 1\ntimeout_s = 2\n')
    env = {**os.environ, "PYTHONPATH": str(shim), "SUFIA_MODELS": str(registry), "MUJOCO_GL": "egl"}
    store = tmp_path / "store"

    def trial_run(model, **extra):
        return subprocess.run([sys.executable, "-m", "sufia.cli", "trial", "run", "--model", model, "--store", str(store),
                               "--format", "json"], env={**env, **extra}, capture_output=True, text=True, timeout=240)

    refused = trial_run("remote")
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert "seccomp is not available" in refused.stderr and "SUFIA_ALLOW_UNCONFINED=1" in refused.stderr
    assert not (store / "trials").exists() or not any((store / "trials").iterdir())
    # Opting out runs it (the endpoint is down, so the trial ends as an infrastructure error,
    # recorded, and trial run exits 1 as it does for any trial the infrastructure ended).
    opted = trial_run("remote", SUFIA_ALLOW_UNCONFINED="1")
    assert opted.returncode == 1 and "running untrusted code without it" in opted.stderr, opted.stderr
    assert json.loads(opted.stdout)["trials"][0]["outcome"] == "error"
    # The scripted reference planner may run unconfined, with a warning.
    reference = trial_run("reference")
    assert reference.returncode == 0 and json.loads(reference.stdout)["trials"][0]["success"], reference.stderr
    assert "scripted planner's code runs without it" in reference.stderr
