"""`sufia --help` and `sufia trial ls` are answered before typer is imported (cli/fast_path.py): on real
processes, their stdout, stderr and exit code are typer's own for the same command line, for the lines
the fast path takes and for those it hands to typer; and the help snapshot is typer's current help."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from sufia.cli.help_snapshot import HELP_BODY, typer_help
from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial

# The entry point as installed, and the same entry point with the fast path switched off (typer answers all).
FAST = "from sufia.cli.main import main; main()"
TYPER = "import sufia.cli.fast_path as fast; fast.fast_command = lambda argv: None; from sufia.cli.main import main; main()"


def run(script: str, *args, env=None, cwd=None) -> tuple[int, str, str]:
    done = subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, cwd=cwd, timeout=120)
    return done.returncode, done.stdout, done.stderr


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("fast-path") / "store"
    small = StreamConfig(duration_s=0.6, frame_rate_hz=2.0, resolution=64)
    with Store.open(path, create=True) as store:
        record_trial(store, "t-lift", small, task="needle_lift")
        record_trial(store, "t-handover", small, task="needle_handover", success=False, model="mixtral")
    return path


def test_the_help_snapshot_is_typers_help():
    usage, body = typer_help().split("\n", 1)
    assert usage == "Usage: sufia [OPTIONS] COMMAND [ARGS]..."
    assert body == HELP_BODY, "a command's help changed: remake the snapshot with `python -m sufia.cli.help_snapshot`"


@pytest.mark.parametrize("columns", ["80", "60"])  # 60: narrower than the snapshot, so typer writes it
def test_help_is_typers_for_any_program_name_and_width(columns, tmp_path):
    env = {"COLUMNS": columns}
    assert run(FAST, "--help", env=env) == run(TYPER, "--help", env=env)
    as_module = [sys.executable, "-m", "sufia.cli", "--help"]
    fast = subprocess.run(as_module, capture_output=True, text=True, env={**os.environ, **env}, timeout=60)
    assert fast.returncode == 0 and fast.stdout.startswith("Usage: python -m sufia.cli [OPTIONS]")
    assert fast.stdout == typer_help("python -m sufia.cli", int(columns))


LS_LINES = [
    [], ["--format=json"], ["--task", "needle_lift", "--outcome", "success", "--format", "json"],
    ["--model", "mixtral", "--variant", "N9", "--perception", "color", "--parent", "t-lift"],
    # Handed to typer: a bad value, a repeat, an option where a value belongs, help.
    ["--outcome", "bogus"], ["--task", "a", "--task", "b"], ["--task", "--model"], ["--help"],
]


@pytest.mark.parametrize("args", LS_LINES, ids=lambda a: " ".join(a) or "bare")
def test_trial_ls_answers_as_typer_does(store_path, args):
    fast = run(FAST, "trial", "ls", "--store", store_path, *args)
    assert fast == run(TYPER, "trial", "ls", "--store", store_path, *args)


def test_trial_ls_errors_as_typer_does(store_path, tmp_path):
    for args in (["--store", tmp_path / "no-store"], ["--store", store_path / "trials"]):
        fast = run(FAST, "trial", "ls", *args)
        assert fast[0] == 2 and fast == run(TYPER, "trial", "ls", *args)
    # No --store: $SUFIA_STORE, else ./sufia-store, the same for both.
    assert run(FAST, "trial", "ls", env={"SUFIA_STORE": str(store_path)}) == run(TYPER, "trial", "ls",
                                                                                env={"SUFIA_STORE": str(store_path)})
    env = {k: v for k, v in os.environ.items() if k != "SUFIA_STORE"}
    fast = subprocess.run([sys.executable, "-c", FAST, "trial", "ls"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert fast.returncode == 2 and "sufia-store" in fast.stderr
