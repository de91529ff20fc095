"""``sufia sim``: run a task's expert solution, render a scene, list the tasks."""

from __future__ import annotations

from pathlib import Path

import typer

from sufia.cli.common import OutputFormat, console, err_console, print_json


def register(app: typer.Typer) -> None:
    sim = typer.Typer(rich_markup_mode=None, help="The simulated dVRK workspace: solve tasks with their experts, render scenes.", no_args_is_help=True)

    @sim.command("solve")
    def solve_cmd(
        task: str = typer.Option(..., help="Task name, e.g. needle_lift."),
        seed: int = typer.Option(0, help="Scenario seed."),
        variant: str = typer.Option(None, help="Needle variant N1-N5 (task default when omitted)."),
        grasp: str = typer.Option("weld", help="Grasp mode: weld (the antipodal rule, default) or friction (stiff contacts, slower)."),
        format: OutputFormat = typer.Option(OutputFormat.table, "--format", help="table or json."),
    ) -> None:
        """Run the task's state-based expert and its success checker."""
        from sufia.tasks.run import solve

        err_console.print(f"solving {task} seed {seed} with the expert ({grasp} grasp)...")
        result = solve(task, seed, variant, grasp=grasp)
        if format is OutputFormat.json:
            print_json(result)
        else:
            verdict = "[green]success[/]" if result["success"] else "[red]failure[/]"
            console.print(
                f"{result['task']} seed {result['seed']} variant {result['variant']}: {verdict} - {result['reason']} "
                f"(sim {result['sim_time_s']:.2f} s, wall {result['wall_time_s']:.2f} s)",
                highlight=False,
            )

    @sim.command("render")
    def render_cmd(
        task: str = typer.Option(..., help="Task name, e.g. needle_handover."),
        seed: int = typer.Option(0, help="Scenario seed."),
        out: Path = typer.Option(..., "--out", help="Directory for rgb.png, depth.png, segmentation.png."),
        variant: str = typer.Option(None, help="Needle variant N1-N5 (task default when omitted)."),
        format: OutputFormat = typer.Option(OutputFormat.table, "--format", help="table or json."),
    ) -> None:
        """Render the scenario's initial endoscope frame to PNG files."""
        from sufia.tasks.run import render

        result = render(task, seed, out, variant)
        if format is OutputFormat.json:
            print_json(result)
        else:
            for kind, path in result["files"].items():
                console.print(f"{kind}: {path}", highlight=False)

    @sim.command("tasks")
    def tasks_cmd(
        tag: str = typer.Option(None, "--tag", help="Only tasks with this tag, e.g. needle, two-arm."),
        format: OutputFormat = typer.Option(OutputFormat.table, "--format", help="table or json."),
    ) -> None:
        """The registered tasks: arms, needle variants, tags and the default instruction."""
        from rich.table import Table

        from sufia.tasks.run import describe_tasks

        rows = describe_tasks(tag)
        if format is OutputFormat.json:
            print_json({"tasks": rows})
            return
        table = Table("task", "arms", "variants", "tags", "instruction")
        for row in rows:
            table.add_row(row["name"], " ".join(row["arms"]), " ".join(row["variants"]) or "-", ", ".join(row["tags"]),
                          row["instruction"])
        console.print(table)

    app.add_typer(sim, name="sim")
