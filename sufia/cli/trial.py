"""`sufia trial ls` and `sufia trial show` (`trial run`, in trial_run.py, joins ``trial_app`` when registered)."""

from __future__ import annotations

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
)
from sufia.cli.trial_ls import list_trials
from sufia.text_safety import neutralise_controls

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
) -> None:
    """List trials: {"trials": [...]} with --format json."""
    list_trials(store, task, model, outcome.value if outcome else None, variant, perception, parent, format)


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
