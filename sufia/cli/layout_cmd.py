"""`sufia foxglove-layout`: write the shipped Foxglove layout, reduced to the topics a trial file has."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from sufia.cli.common import STORE_OPTION, err_console, open_store


def foxglove_layout_command(
    trial_id: str | None = typer.Option(None, "--trial", help="Name only the topics this trial's file has."),
    out: Path | None = typer.Option(None, "--out", help="Layout file to write (default: stdout)."),
    store: Path | None = STORE_OPTION,
) -> None:
    """Write the Foxglove layout (endoscope video, 3D scene, tip/jaw/joint plots, log) for trial files.
    Import it in Foxglove with Layouts > Import from file."""
    from sufia.store.foxglove_layout import layout_for

    topics = None
    if trial_id is not None:
        with open_store(store) as opened:
            topics = set(opened.read_trial(trial_id, sensors=False).topic_counts)
    text = json.dumps(layout_for(topics), indent=2) + "\n"
    if out is None:
        typer.echo(text, nl=False)
        return
    out.write_text(text)
    err_console.print(f"wrote {out}")


def register(app: typer.Typer) -> None:
    app.command("foxglove-layout")(foxglove_layout_command)
