"""Shared CLI plumbing: the typer options every command that reads a store shares; the rest
(consoles, output formats, store location, JSON) lives in cli/output.py, which imports no typer."""

from __future__ import annotations

import typer

from sufia.cli.output import (
    DEFAULT_STORE_DIR,
    STORE_ENV,
    LazyConsole,
    OutcomeFilter,
    OutputFormat,
    console,
    err_console,
    open_store,
    print_json,
    resolve_store,
    stdout_is_terminal,
)

__all__ = [
    "DEFAULT_STORE_DIR",
    "FORMAT_OPTION",
    "MODEL_FILTER",
    "OUTCOME_FILTER",
    "PERCEPTION_FILTER",
    "STORE_ENV",
    "STORE_OPTION",
    "TASK_FILTER",
    "VARIANT_FILTER",
    "LazyConsole",
    "OutcomeFilter",
    "OutputFormat",
    "console",
    "err_console",
    "open_store",
    "print_json",
    "resolve_store",
    "stdout_is_terminal",
]

# Options shared by every command that reads a store or filters trials (one definition each).
STORE_OPTION = typer.Option(None, "--store", help="Store directory (default: $SUFIA_STORE, else ./sufia-store).")
FORMAT_OPTION = typer.Option(OutputFormat.table, "--format", help="table or json (json: stdout holds only the document).")
TASK_FILTER = typer.Option(None, "--task", help="Only trials of this task.")
MODEL_FILTER = typer.Option(None, "--model", help="Only trials of this model (registry short name).")
OUTCOME_FILTER = typer.Option(None, "--outcome", help="Only trials with this outcome.")
VARIANT_FILTER = typer.Option(None, "--variant", help="Only trials of this needle variant.")
PERCEPTION_FILTER = typer.Option(None, "--perception", help="Only trials with this perception module.")
