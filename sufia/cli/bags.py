"""`sufia export` (a trial to a rosbag2 or ROS 1 bag) and `sufia import` (a bag to an imported trial)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from sufia.cli.common import FORMAT_OPTION, STORE_OPTION, OutputFormat, err_console, open_store, print_json


class BagFormatChoice(str, Enum):
    rosbag2 = "rosbag2"
    ros1 = "ros1"


def export_command(
    trial_id: str = typer.Argument(..., help="Trial id."),
    store: Path | None = STORE_OPTION,
    to: BagFormatChoice = typer.Option(..., "--to", help="rosbag2 (MCAP storage) or ros1."),
    out: Path = typer.Option(..., "--out", help="Bag to create (a directory for rosbag2, a .bag file for ros1)."),
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """Export the trial's robot, camera and tf topics as a ROS bag."""
    from sufia.store.bags import export_trial

    with open_store(store) as opened:
        report = export_trial(opened, trial_id, to.value, out)
    if format == OutputFormat.json:
        print_json(report.as_dict())
    else:
        err_console.print(f"wrote {sum(report.topics.values())} messages on {len(report.topics)} topics to {out}")


def import_command(
    bag: Path = typer.Argument(..., help="A rosbag2 directory or ROS 1 .bag file (e.g. a dVRK recording)."),
    store: Path | None = STORE_OPTION,
    task: str = typer.Option("imported", "--task", help="Task name to file the recording under."),
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """Import a bag as a trial for review (imported=True, not replayable)."""
    from sufia.store.bags import import_bag

    with open_store(store, create=True) as opened:
        summary = import_bag(opened, bag, task=task)
    if format == OutputFormat.json:
        print_json({"trials": [summary.model_dump(mode="json")]})
    else:
        err_console.print(f"imported {bag} as trial {summary.id}")
        typer.echo(summary.id)


def register(app: typer.Typer) -> None:
    app.command("export")(export_command)
    app.command("import")(import_command)
