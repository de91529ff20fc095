"""`sufia trial ls` and `sufia trial show` (`trial run`, in trial_run.py, joins ``trial_app`` when registered)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import typer

from sufia.cli.common import (
    FORMAT_OPTION,
    MODEL_FILTER,
    OUTCOME_FILTER,
    PERCEPTION_FILTER,
    STORE_OPTION,
    TASK_FILTER,
    VARIANT_FILTER,
    OutcomeFilter,
    OutputFormat,
    console,
    err_console,
    open_store,
    print_json,
    resolve_store,
    stdout_is_terminal,
)
from sufia.text_safety import neutralise_controls

TERMINAL_ROWS = 200  # what `trial ls` shows at a terminal without --limit: the newest trials
trial_app = typer.Typer(rich_markup_mode=None, name="trial", help="Run, list and inspect trials.", no_args_is_help=True)


@trial_app.command("ls")
def ls(
    store: Path | None = STORE_OPTION,
    task: str | None = TASK_FILTER,
    model: str | None = MODEL_FILTER,
    outcome: OutcomeFilter | None = OUTCOME_FILTER,
    variant: str | None = VARIANT_FILTER,
    perception: str | None = PERCEPTION_FILTER,
    parent: str | None = typer.Option(None, "--parent", help="Only replays of this trial."),
    format: OutputFormat = FORMAT_OPTION,
    limit: int | None = typer.Option(
        None, "--limit", min=0, help=f"Only the newest N trials (0: all). At a terminal the table shows the newest {TERMINAL_ROWS} by default."),
) -> None:
    """List trials, oldest first: {"trials": [...]} with --format json."""
    from sufia.store.listing import LISTING_FIELDS, TABLE_FIELDS, count, json_objects, listing

    filters = {k: v for k, v in dict(task=task, model=model, outcome=outcome.value if outcome else None, variant=variant,
                                     perception=perception, parent_id=parent).items() if v is not None}
    store_path = resolve_store(store)
    newest = limit or None
    # Rows straight from the index (store/listing.py): no SQLAlchemy, pydantic or model per row on a SQLite store.
    if format == OutputFormat.json and not sys.stdout.isatty():  # piped: compact, each object built by the database
        sys.stdout.write('{"trials":[' + ",".join(json_objects(store_path, filters, newest)) + "]}\n")
        sys.stdout.flush()
        return
    rich_table = format != OutputFormat.json and stdout_is_terminal()
    if rich_table and limit is None:
        newest = TERMINAL_ROWS  # a terminal table of 100,000 rows takes rich minutes and shows nobody anything
    trials = listing(store_path, LISTING_FIELDS if format == OutputFormat.json else TABLE_FIELDS, filters, newest)
    if format == OutputFormat.json:
        print_json({"trials": trials})  # at a terminal: indented
        return
    rows = [ls_row(t) for t in trials]
    if not rich_table:  # piped: every column whole, aligned plain text (grep, awk and cut work on it)
        sys.stdout.write(plain_columns(LS_COLUMNS, rows) + "\n")
        sys.stdout.flush()
        return
    columns = fit_columns(LS_COLUMNS, rows, console.width)
    from rich.table import Table

    total = count(store_path, filters) if newest is not None and len(trials) == newest else len(trials)
    shown = f"the newest {len(trials)} of {total}" if total > len(trials) else f"{len(trials)}"
    table = Table(title=f"{shown} trial(s) in {store_path}")
    for column in columns:
        table.add_column(column, no_wrap=True, justify="right" if column in NUMERIC_COLUMNS else "left")
    for row in rows:
        table.add_row(*(row[c] for c in columns))
    console.print(table)
    if len(columns) < len(LS_COLUMNS):
        left_out = ", ".join(c for c in LS_COLUMNS if c not in columns)
        err_console.print(f"(narrow terminal: {left_out} left out; --format json has every field)", highlight=False)
    if total > len(trials) and limit is None:
        err_console.print(f"({total - len(trials)} older trial(s) not shown: --limit 0 lists every one)", highlight=False)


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


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit or limit <= 0 else text[:limit] + f" … [{len(text) - limit} more chars]"


def _purpose(entry: dict[str, Any]) -> str:
    """'scene-context ' before the calls of --scene-context; nothing before the planner's."""
    purpose = entry.get("purpose", "planner")
    return "" if purpose == "planner" else purpose.replace("_", "-") + " "


def _describe(entry: dict[str, Any], limit: int) -> str:
    kind = entry["kind"]
    if kind == "llm_request":
        last = entry["messages"][-1]["content"] if entry["messages"] else ""
        images = "".join(f", image of frame {image['frame_index']} sha256 {image['sha256'][:12]}…"
                         for image in entry.get("images") or [])
        return (f"{_purpose(entry)}LLM #{entry['call_index']} request to {entry['model_id']} ({len(entry['messages'])} "
                f"messages{images}): {_clip(last, limit)}")
    if kind == "llm_response":
        usage = entry["usage"]
        head = (f"{_purpose(entry)}LLM #{entry['call_index']} response ({entry['finish_reason']}, {usage['prompt_tokens']}+"
                f"{usage['completion_tokens']} tokens, {entry['latency_s']:.2f} s)")
        return head + (f" ERROR {entry['error']}" if entry.get("error") else f":\n{_clip(entry['text'], limit)}")
    if kind == "code":
        status = "accepted" if entry["accepted"] else f"REJECTED ({entry['rejection']})"
        text = f"code block #{entry['block_index']} {status}:\n{_clip(entry['code'], limit)}"
        if entry["stdout"]:
            text += f"\n  stdout: {_clip(entry['stdout'], limit)}"
        if entry["exception"]:
            text += f"\n  exception: {_clip(entry['exception'], limit)}"
        return text
    if kind == "api_call":
        args = ", ".join(f"{k}={v!r}" for k, v in entry["arguments"].items())
        return f"api #{entry['call_id']} {entry['function']}({args})"
    if kind == "api_result":
        text = f"  -> #{entry['call_id']} {entry['function']}: {entry['result']!r}"
        if entry["printed"]:
            text += f" printed {_clip(entry['printed'], limit)!r}"
        return text + (f" ERROR {entry['error']}" if entry["error"] else "")
    if kind == "event":
        return f"event {entry['event']}: {entry['message']}"
    if kind == "outcome":
        return f"OUTCOME {entry['outcome']} ({entry['failure_mode'] or '-'}): {entry['reason']}"
    return f"{kind}"


@trial_app.command("show")
def show(
    trial_id: str = typer.Argument(..., help="Trial id (see `sufia trial ls`)."),
    store: Path | None = STORE_OPTION,
    full: bool = typer.Option(False, "--full", help="Do not shorten long texts."),
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """The trial's summary, then the timeline of LLM turns, code, API calls and events."""
    with open_store(store) as opened:
        summary = opened.get(trial_id)
        timeline, problem = opened.timeline(trial_id)
    entries = [entry.as_dict() for entry in timeline if entry.kind != "camera_meta"]
    if format == OutputFormat.json:
        print_json({"trial": summary.model_dump(mode="json"), "problem": problem, "timeline": entries})
        return
    fields = summary.model_dump(mode="json")
    from rich.markup import escape
    from rich.panel import Panel

    body = "\n".join(f"[bold]{k}[/]: {escape(neutralise_controls(str(v)))}" for k, v in fields.items() if v not in (None, {}, ""))
    console.print(Panel(body, title=f"trial {summary.id}", expand=False), highlight=False)
    if problem:
        err_console.print(f"[yellow]warning:[/] {problem}")
    limit = 0 if full else 400
    if not entries:
        console.out("(no LLM turns, code, API calls or events recorded)"
                    + (" - imported recording; see `sufia export` for its topics" if summary.imported else ""))
    for entry in entries:
        text = _describe(entry, limit) if entry["kind"] in {"llm_request", "llm_response", "code", "api_call", "api_result",
                                                            "event", "outcome"} else str(entry)
        # Recorded text comes from the LLM and its code: a terminal must show escape sequences, not obey them.
        console.out(f"{entry.get('sim_time_s', 0.0):8.3f}s  {neutralise_controls(text)}", highlight=False)


def register(app: typer.Typer) -> None:
    app.add_typer(trial_app, name="trial")
