"""The commands that must answer at once, answered before typer is imported.

typer 0.29 with its vendored click costs ~0.1 s to import and ~0.1 s more to coerce a command's
parameters (it builds pydantic TypeAdapters), against a bare interpreter's ~0.1 s: `sufia --help`
and `sufia trial ls` would cost more in typer than in their work. So cli/main.py asks
:func:`fast_command` first. It answers only a command line it fully understands, with typer's own
output: `sufia --help` from a snapshot of typer's help text (cli/help_snapshot.py, checked against
typer by tests/test_cli_fast_path.py), and `sufia trial ls` with plain ``--option value`` pairs of
valid values by the same function as the typer command (cli/trial_ls.py). Anything else (another
command, a sub-command's --help, an unknown option, a bad or repeated value, a terminal width the
snapshot was not taken at) goes to typer, which parses, reports and exits as always.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path

from sufia.cli.output import OutcomeFilter, OutputFormat

# `trial ls` options (cli/trial.py): each takes one value; None takes any, a tuple lists typer's choices.
TRIAL_LS_OPTIONS: dict[str, tuple[str, ...] | None] = {
    "--store": None, "--task": None, "--model": None, "--variant": None, "--perception": None, "--parent": None, "--limit": None,
    "--outcome": tuple(choice.value for choice in OutcomeFilter), "--format": tuple(choice.value for choice in OutputFormat),
}


def fast_command(argv: list[str]) -> Callable[[], None] | None:
    """The answer to ``sufia *argv`` if it is one of the quick commands, else None (typer's turn)."""
    if argv == ["--help"]:
        return top_help()
    if argv[:2] == ["trial", "ls"]:
        return trial_ls(argv[2:])
    return None


def top_help() -> Callable[[], None] | None:
    import shutil

    from sufia.cli.help_snapshot import HELP_BODY, HELP_WIDTH, USAGE_ARGUMENTS

    # click's HelpFormatter width, from the same terminal size click would read.
    width = max(min(shutil.get_terminal_size().columns, 80) - 2, 50)
    usage = f"Usage: {program_name()} {USAGE_ARGUMENTS}"
    if width != HELP_WIDTH or len(usage) > width:  # typer would wrap it otherwise than the snapshot
        return None

    def write() -> None:
        sys.stdout.write(usage + "\n" + HELP_BODY)
        sys.stdout.flush()

    return write


def program_name() -> str:
    """What click calls the program in its usage line (typer._click.utils._detect_program_name, POSIX)."""
    main = sys.modules["__main__"]
    path = sys.argv[0]
    package = getattr(main, "__package__", None)
    if package in {None, ""}:
        return os.path.basename(path)
    name = os.path.splitext(os.path.basename(path))[0]
    module = package if name == "__main__" else f"{package}.{name}"
    return f"python -m {module.lstrip('.')}"


def trial_ls(args: list[str]) -> Callable[[], None] | None:
    values: dict[str, str] = {}
    rest = list(args)
    while rest:
        option, equals, value = rest.pop(0).partition("=")
        if not equals:  # `--option value`, not `--option=value`
            if not rest:
                return None
            value = rest.pop(0)
        choices = TRIAL_LS_OPTIONS.get(option, ())
        # Unknown, repeated, empty, option-like or out-of-choice values: typer decides what they mean.
        if choices == () or option in values or not value or value.startswith("-") or (choices and value not in choices):
            return None
        if option == "--limit" and not (value.isascii() and value.isdigit()):  # typer's int, min 0: a count
            return None
        values[option] = value
    from sufia.cli.trial_ls import list_trials

    store = values.get("--store")

    def write() -> None:
        list_trials(Path(store) if store is not None else None, values.get("--task"), values.get("--model"),
                    values.get("--outcome"), values.get("--variant"), values.get("--perception"), values.get("--parent"),
                    OutputFormat(values.get("--format", "table")),
                    int(values["--limit"]) if "--limit" in values else None)

    return write
