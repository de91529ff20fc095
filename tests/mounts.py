"""Real mounts for tests: a read-only bind mount or a small tmpfs, inside a private mount namespace.

Each script runs under ``unshare -m`` (root only), so its mounts vanish with it and the host never
sees them; every sufia command inside it is a real subprocess whose exit code and output the script
writes to files outside the mount."""

from __future__ import annotations

import os
import shutil
import subprocess

UNSHARE = shutil.which("unshare")


def mount_namespace_reason() -> str | None:
    """None when this machine can mount in a private namespace, else why not."""
    if os.geteuid() != 0:
        return "mounting needs root (unshare -m + mount)"
    if UNSHARE is None:
        return "util-linux unshare is not installed"
    probe = subprocess.run([UNSHARE, "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt && umount /mnt"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        return f"cannot mount in a private namespace here: {probe.stderr.strip()}"
    return None


def run_in_namespace(script: str, timeout: int = 600, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run a shell script (set -u) in a private mount namespace."""
    return subprocess.run([UNSHARE, "-m", "--propagation", "private", "bash", "-uc", script], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


def command_lines(commands: dict[str, list[str]], out_dir: str, python: str) -> str:
    """Shell lines running each named sufia command, its stdout, stderr and exit code saved as NAME.out/.err/.rc."""
    import shlex

    lines = []
    for name, args in commands.items():
        argv = " ".join(shlex.quote(a) for a in [python, "-m", "sufia.cli", *args])
        lines.append(f"{argv} >{out_dir}/{name}.out 2>{out_dir}/{name}.err; echo $? >{out_dir}/{name}.rc")
    return "\n".join(lines)


def results(out_dir, names) -> dict[str, tuple[int, str, str]]:
    from pathlib import Path

    out = {}
    for name in names:
        base = Path(out_dir) / name
        out[name] = (int((base.with_suffix(".rc")).read_text()), base.with_suffix(".out").read_text(),
                     base.with_suffix(".err").read_text())
    return out
