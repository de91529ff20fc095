"""Every read command works on a read-only store; a command that must write says the store is read-only.

The store is a real read-only bind mount (``mount --bind`` then ``mount -o remount,ro,bind`` in a
private mount namespace), the way an auditor receives a copy. Where this machine cannot mount
(not root), a copy with its write permissions removed stands in: the index is then opened with
SQLite's immutable URI the same way."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import sys
from pathlib import Path

import pytest
from ledger_helpers import sufia
from mounts import command_lines, mount_namespace_reason, results, run_in_namespace

READ_COMMANDS = {
    "ls": ["trial", "ls", "--format", "json"],
    "show": ["trial", "show", "{id}", "--format", "json"],
    "report": ["report", "--format", "json"],
    "report_html": ["report", "--format", "html", "--out", "{out}/report.html"],
    "audit": ["audit", "{id}", "--out", "{out}/audit.html"],
    "verify": ["audit", "verify", "--all"],
    "verify_one": ["audit", "verify", "{id}", "--format", "json"],
    "export": ["export", "{id}", "--to", "rosbag2", "--out", "{out}/bag"],
    "offline_replay": ["replay", "{id}", "--perception", "color", "--offline", "--format", "json"],
    "ledger_head": ["store", "ledger", "head"],
    "ledger_export": ["store", "ledger", "export"],
}
WRITE_COMMANDS = {
    "reindex": ["store", "reindex"],
    "run": ["trial", "run"],
    "annotate": ["audit", "annotate", "{id}", "--reviewer", "r", "--verdict", "confirmed", "--reason", "checked"],
    "replay": ["replay", "{id}"],
}


def tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, str]:
    store = tmp_path_factory.mktemp("ro") / "store"
    done = sufia("trial", "run", "--perception", "color", "--format", "json", store=store)
    assert done.returncode == 0, done.stderr
    return store, json.loads(done.stdout)["trials"][0]["id"]


def fill(commands: dict[str, list[str]], trial_id: str, out: Path) -> dict[str, list[str]]:
    return {name: [a.format(id=trial_id, out=out) for a in args] for name, args in commands.items()}


def run_read_only(store: Path, trial_id: str, out: Path, drop_index: bool = False) -> dict[str, tuple[int, str, str]]:
    """Run every command against a read-only view of ``store``; returns name -> (exit code, stdout, stderr)."""
    commands = fill({**READ_COMMANDS, **WRITE_COMMANDS}, trial_id, out)
    reason = mount_namespace_reason()
    if reason is None:
        view = out / "view"
        view.mkdir()
        script = "\n".join([
            "set -e",
            f"mount --bind {store} {view}",
            f"mount -o remount,ro,bind {view}",
            f"if touch {view}/probe 2>/dev/null; then echo 'mount is writable' >&2; exit 3; fi",
            "set +e",
            command_lines(commands, str(out), sys.executable),
        ])
        done = run_in_namespace(script, env={"SUFIA_STORE": str(view), "MUJOCO_GL": "egl", "COLUMNS": "200"})
        assert done.returncode == 0, done.stderr
    elif os.geteuid() == 0:
        pytest.skip(f"no read-only mount possible ({reason}), and as root a chmod'ed copy is still writable")
    else:
        for path in [store, *store.rglob("*")]:
            path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
        try:
            for name, args in commands.items():
                done = sufia(*args, store=store)
                (out / f"{name}.rc").write_text(str(done.returncode))
                (out / f"{name}.out").write_text(done.stdout)
                (out / f"{name}.err").write_text(done.stderr)
        finally:
            for path in [store, *store.rglob("*")]:
                path.chmod(path.stat().st_mode | stat.S_IWUSR)
    return results(out, commands)


@pytest.mark.parametrize("drop_index", [False, True], ids=["with-index", "files-only"])
def test_read_commands_work_on_a_read_only_mount(recorded, tmp_path, drop_index):
    source, trial_id = recorded
    store = tmp_path / "store"
    shutil.copytree(source, store)
    if drop_index:  # an auditor given only the files: the index is built in memory, nothing written
        for name in ("index.sqlite", "index.sqlite-wal", "index.sqlite-shm"):
            (store / name).unlink(missing_ok=True)
    before = tree_digest(store)
    out = tmp_path / "out"
    out.mkdir()
    ran = run_read_only(store, trial_id, out)
    for name in READ_COMMANDS:
        code, stdout, stderr = ran[name]
        assert code == 0, (name, stdout, stderr)
        assert "Traceback" not in stderr, (name, stderr)
    assert json.loads(ran["ls"][1])["trials"][0]["id"] == trial_id
    assert f"{trial_id}: OK" in ran["verify"][1]
    assert json.loads(ran["offline_replay"][1])["offline"][0]["trial_id"] == trial_id
    assert (out / "report.html").is_file() and (out / "audit.html").is_file() and (out / "bag").is_dir()
    for name in WRITE_COMMANDS:
        code, stdout, stderr = ran[name]
        assert code == 2, (name, stdout, stderr)
        lines = [line for line in stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "is read-only" in lines[0] and "/view" in lines[0], (name, stderr)
    assert tree_digest(store) == before  # nothing was written
