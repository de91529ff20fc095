"""``sufia report``: success/failure tables, model and perception comparisons, paired replays."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from sufia.cli.common import (
    MODEL_FILTER,
    OUTCOME_FILTER,
    PERCEPTION_FILTER,
    STORE_OPTION,
    TASK_FILTER,
    VARIANT_FILTER,
    OutcomeFilter,
    console,
    err_console,
    open_store,
    print_json,
)


class ReportFormat(str, Enum):
    table = "table"
    md = "md"
    csv = "csv"
    json = "json"
    latex = "latex"
    html = "html"


class Grouping(str, Enum):
    task = "task"
    model = "model"
    variant = "variant"
    perception = "perception"
    prompt = "prompt"


def report(
    store: Path | None = STORE_OPTION,
    task: str | None = TASK_FILTER,
    model: str | None = MODEL_FILTER,
    outcome: OutcomeFilter | None = OUTCOME_FILTER,
    variant: str | None = VARIANT_FILTER,
    perception: str | None = PERCEPTION_FILTER,
    by: Grouping = typer.Option(Grouping.task, "--by", help="task: Table I; variant: Table II; model / perception / prompt: x tasks."),
    compare: tuple[str, str] | None = typer.Option(
        None, "--compare", help="Paired comparison of two sides, e.g. --compare reference gpt-4 or perception:A perception:B."
    ),
    output_format: ReportFormat = typer.Option(ReportFormat.table, "--format", help="table, md, csv, json, latex or html."),
    out: Path | None = typer.Option(None, "--out", help="Write to this file instead of stdout."),
    include_exact_replays: bool = typer.Option(
        False, "--include-exact-replays", help="Also count exact replays (model 'recorded'), which repeat their originals."
    ),
) -> None:
    """Tables of success rates (Wilson 95 % intervals), failure modes and cost over a store."""
    from sufia.reports import render_text
    from sufia.reports.report import report_from_store

    opened = open_store(store)
    result = report_from_store(
        opened, by=by.value, compare=compare, include_exact_replays=include_exact_replays, task=task, model=model,
        outcome=outcome.value if outcome else None, variant=variant, perception=perception,
    )
    if output_format is ReportFormat.table and out is None:
        for table in render_text.rich_tables(result):
            console.print(table)
        if result.ledger_line():
            console.print(result.ledger_line(), highlight=False, soft_wrap=True)
        return
    if output_format is ReportFormat.json and out is None:
        print_json(result.as_json())
        return
    if output_format is ReportFormat.html:
        from sufia.reports.render_html import render_html

        text = render_html(result, opened)
    elif output_format is ReportFormat.json:
        text = render_text.to_json_text(result) + "\n"
    elif output_format is ReportFormat.table:
        text = render_text.to_markdown(result)
    else:
        text = {"md": render_text.to_markdown, "csv": render_text.to_csv, "latex": render_text.to_latex}[output_format.value](result)
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
        err_console.print(f"wrote {out}")


def register(app: typer.Typer) -> None:
    app.command("report")(report)
