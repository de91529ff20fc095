"""`sufia store ...`: maintenance of a trial store (rebuilding the index from the trial files)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from sufia.cli.common import FORMAT_OPTION, STORE_OPTION, OutputFormat, console, open_store, print_json

store_app = typer.Typer(name="store", help="Maintain a trial store (MCAP files + SQLite index).", no_args_is_help=True)



@store_app.command("reindex")
def reindex(store: Optional[Path] = STORE_OPTION, format: OutputFormat = FORMAT_OPTION) -> None:
    """Rebuild the index from the trial files alone; trials whose file vanished are marked missing."""
    with open_store(store) as opened:
        report = opened.reindex()
    if format == OutputFormat.json:
        print_json(report.as_dict())
        return
    console.print(f"indexed {len(report.indexed)} complete trial(s) in {opened.path}")
    for trial_id in report.incomplete:
        console.print(f"[yellow]incomplete[/]: {trial_id}")
    for trial_id in report.missing:
        console.print(f"[red]missing file[/]: {trial_id}")
    for name, reason in report.corrupt.items():
        console.print(f"[red]corrupt[/]: {name}: {reason}")


@store_app.command("repair")
def repair(trial_id: str = typer.Argument(..., help="Trial id of an incomplete trial (recorder killed)."),
           store: Optional[Path] = STORE_OPTION, format: OutputFormat = FORMAT_OPTION) -> None:
    """Rewrite an incomplete trial file as a complete MCAP (summary, indexes) with every message that survived."""
    from sufia.store.repair import repair_trial

    with open_store(store) as opened:
        report = repair_trial(opened, trial_id)
    if format == OutputFormat.json:
        print_json(report.as_dict())
        return
    console.print(f"repaired {trial_id}: {report.messages} messages and {report.attachments} attachments kept "
                  f"(reading stopped: {report.stopped}); original kept as {report.backup}")


def register(app: typer.Typer) -> None:
    app.add_typer(store_app, name="store")
