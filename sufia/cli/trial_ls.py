"""`sufia trial ls`'s output, without typer: `trial ls` answers from cli/fast_path.py before typer (and
the pydantic it loads) is imported; the typer command in cli/trial.py calls the same function."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from sufia.cli.output import OutputFormat, console, err_console, print_json, resolve_store, stdout_is_terminal


def list_trials(store: Path | None, task: str | None, model: str | None, outcome: str | None, variant: str | None,
                perception: str | None, parent: str | None, format: OutputFormat) -> None:
    """List trials: {"trials": [...]} with --format json."""
    from sufia.store.listing import LISTING_FIELDS, TABLE_FIELDS, json_objects, listing

    filters = {k: v for k, v in dict(task=task, model=model, outcome=outcome, variant=variant,
                                     perception=perception, parent_id=parent).items() if v is not None}
    store_path = resolve_store(store)
    # Rows straight from the index (store/listing.py): no SQLAlchemy, pydantic or model per row on a SQLite store.
    if format == OutputFormat.json and not sys.stdout.isatty():  # piped: compact, each object built by the database
        sys.stdout.write('{"trials":[' + ",".join(json_objects(store_path, filters)) + "]}\n")
        sys.stdout.flush()
        return
    trials = listing(store_path, LISTING_FIELDS if format == OutputFormat.json else TABLE_FIELDS, filters)
    if format == OutputFormat.json:
        print_json({"trials": trials})  # at a terminal: indented
        return
    rows = [ls_row(t) for t in trials]
    if not stdout_is_terminal():  # piped: every column whole, aligned plain text (grep, awk and cut work on it)
        sys.stdout.write(plain_columns(LS_COLUMNS, rows) + "\n")
        sys.stdout.flush()
        return
    columns = fit_columns(LS_COLUMNS, rows, console.width)
    from rich.table import Table

    table = Table(title=f"{len(trials)} trial(s) in {store_path}")
    for column in columns:
        table.add_column(column, no_wrap=True, justify="right" if column in NUMERIC_COLUMNS else "left")
    for row in rows:
        table.add_row(*(row[c] for c in columns))
    console.print(table)
    if len(columns) < len(LS_COLUMNS):
        left_out = ", ".join(c for c in LS_COLUMNS if c not in columns)
        err_console.print(f"(narrow terminal: {left_out} left out; --format json has every field)", highlight=False)


def ls_row(t: Any) -> dict[str, str]:
    """One trial's cells in `trial ls` (``t``: a listing row or a TrialSummary's dump)."""
    return {"id": t["id"], "task": t["task"], "model": t["model"], "variant": t["variant"] or "", "seed": str(t["seed"]),
            "outcome": t["outcome"] + (f"/{t['failure_mode']}" if t["failure_mode"] else ""),
            "steps": str(t["planning_steps"]), "llm": str(t["llm_calls"]), "sim s": f"{t['sim_time_s']:.2f}",
            "status": t["status"] + (" (imported)" if t["imported"] else "")}


LS_COLUMNS = ("id", "task", "model", "variant", "seed", "outcome", "steps", "llm", "sim s", "status")
NUMERIC_COLUMNS = {"seed", "steps", "llm", "sim s"}
# Dropped first when a terminal is too narrow (the id and the outcome always stay, whole).
DROP_ORDER = ("variant", "llm", "steps", "seed", "sim s", "status", "model", "task")


def plain_columns(columns: tuple[str, ...], rows: list[dict[str, str]]) -> str:
    widths = {c: max([len(c)] + [len(r[c]) for r in rows]) for c in columns}
    lines = ["  ".join(c.ljust(widths[c]) for c in columns).rstrip()]
    lines += ["  ".join(r[c].ljust(widths[c]) for c in columns).rstrip() for r in rows]
    return "\n".join(lines)


def fit_columns(columns: tuple[str, ...], rows: list[dict[str, str]], width: int) -> list[str]:
    """The columns that fit a rich table of ``width`` without truncating any cell (borders + 2 padding each)."""
    kept = list(columns)
    need = lambda cols: 1 + sum(max([len(c)] + [len(r[c]) for r in rows]) + 3 for c in cols)  # noqa: E731
    for column in DROP_ORDER:
        if need(kept) <= width:
            break
        kept.remove(column)
    return kept
