"""`sufia perception ...`: the store as a segmentation data set, training a network, screening a model.

torch and onnxruntime are imported inside the commands, never when the CLI starts.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from sufia.cli.common import FORMAT_OPTION, STORE_OPTION, OutputFormat, console, err_console, open_store, print_json
from sufia.errors import UsageError

perception_app = typer.Typer(name="perception", no_args_is_help=True,
                             help="Perception data sets, training and screening (docs/perception-onnx.md).")

WHERE_OPTION = typer.Option(None, "--where", help="Only trials matching, e.g. \"task=needle_lift variant=N3\" (default: all).")


def _matching_ids(opened, where: str | None) -> list[str]:
    from sufia.cli.replay_cmd import parse_where

    filters = parse_where(where) if where else {}
    ids = [t.id for t in opened.trials(where=filters) if not t.imported and t.status == "complete"]
    if not ids:
        raise UsageError(f"no complete trials match --where {where!r}" if where else "the store holds no complete trials")
    return ids


@perception_app.command("dataset")
def dataset(
    out: Path = typer.Option(..., "--out", help="New directory for the data set (PNG images and masks + manifest.json)."),
    where: str | None = WHERE_OPTION,
    store: Path | None = STORE_OPTION,
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """Export the recorded camera frames (RGB, depth) of matching trials with their instance masks."""
    from sufia.perception.dataset import export_dataset

    with open_store(store) as opened:
        manifest = export_dataset(opened, _matching_ids(opened, where), out)
    summary = {"out": str(out), "trials": manifest["trials"], "frames": len(manifest["frames"]), "format": manifest["format"]}
    if format == OutputFormat.json:
        print_json(summary)
    else:
        console.print(f"wrote {summary['frames']} frames of {summary['trials']} trials to {out}", highlight=False)


@perception_app.command("train")
def train(
    data: Path = typer.Option(..., "--data", exists=True, file_okay=False, help="Data set directory (sufia perception dataset)."),
    out: Path = typer.Option(..., "--out", dir_okay=False, help="ONNX file to write."),
    steps: int = typer.Option(600, min=1, help="Optimiser steps."),
    batch: int = typer.Option(8, min=1, help="Crops per step."),
    crop: int = typer.Option(96, min=16, help="Crop size, pixels (training resolution; inference runs on whole frames)."),
    width: int = typer.Option(12, min=2, help="Channels of the network's first level."),
    seed: int = typer.Option(0, help="Seed of the split, the crops and the initial weights."),
    validation: float = typer.Option(0.2, min=0.0, max=0.9, help="Fraction of the trials held out for validation."),
) -> None:
    """Train the small segmentation network and export it to ONNX; prints per-class IoU as JSON."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sufia.perception.train import TrainOptions
    from sufia.perception.train import train as run_training

    options = TrainOptions(steps=steps, batch=batch, crop=crop, width=width, seed=seed, validation_fraction=validation)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("loss {task.fields[loss]}"),
                  TimeElapsedColumn(), console=err_console.real, transient=True) as progress:
        bar = progress.add_task("training", total=steps, loss="-")

        def advance(step: int, _total: int, loss: float) -> None:
            progress.update(bar, completed=step, loss=f"{loss:.4f}")

        result = run_training(data, out, options, progress=advance)
    print(json.dumps({"out": str(out), **result.as_dict()}, indent=2))


@perception_app.command("screen")
def screen(
    perception: str = typer.Option(..., "--perception", help="Module to screen: a name or onnx:PATH."),
    where: str | None = WHERE_OPTION,
    store: Path | None = STORE_OPTION,
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """Run a perception module on every recorded perception frame of matching trials (no simulation):
    found and error against ground truth per object and variant, beside the recorded module's."""
    from sufia.replay.offline import screen_perception

    with open_store(store) as opened:
        rows = screen_perception(opened, _matching_ids(opened, where), perception)
    if format == OutputFormat.json:
        print_json({"perception": perception, "rows": rows})
        return
    from rich.table import Table

    table = Table(title=f"offline perception screen: {perception}")
    for column in ("variant", "object", "frames", "found", "median mm", "recorded median mm"):
        table.add_column(column, justify="right" if column not in ("variant", "object") else "left")
    for row in rows:
        table.add_row(str(row["variant"]), row["object"], str(row["frames"]), f"{row['found_rate']:.0%}",
                      _mm(row["median_error_m"]), _mm(row["recorded_median_error_m"]))
    console.print(table)


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value * 1000:.2f}"


def register(app: typer.Typer) -> None:
    app.add_typer(perception_app, name="perception")
