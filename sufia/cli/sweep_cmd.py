"""`sufia sweep plan|run SWEEP.toml`: a grid of trials from a sweep file, resumable (docs/sweeps.md).

Exit codes of `sweep run`: 0 every planned cell has a complete trial; 1 some cell has none (its trial
ended by the infrastructure, crashed, or its worker died; or the disk/index failed): run the same
command again to run just those; 2 bad sweep file or options (nothing run); 130 interrupted.
`sweep status` runs nothing: 0 every planned cell is complete, 1 some is not, 2 bad sweep file.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any

import typer

from sufia.cli.common import FORMAT_OPTION, STORE_OPTION, OutputFormat, console, err_console, print_json, resolve_store
from sufia.errors import UsageError

sweep_app = typer.Typer(help="Run grids of trials from a sweep file (tasks × variants × seeds × models × ...), resumably.",
                        no_args_is_help=True)

SWEEP_FILE = typer.Argument(..., dir_okay=False, help="Sweep file (TOML, one [sweep] table; docs/sweeps.md).")
INDEX_OPTION = typer.Option(None, "--index", envvar="SUFIA_INDEX_URL",
                            help="Index database URL (default <store>/index.sqlite), e.g. postgresql+psycopg://host/db.")


class Executor(str, Enum):
    local = "local"
    ray = "ray"


@sweep_app.command("plan")
def plan_command(sweep_file: Path = SWEEP_FILE, index: str | None = INDEX_OPTION, store: Path | None = STORE_OPTION,
                 format: OutputFormat = FORMAT_OPTION) -> None:
    """Print the cells of a sweep and their count, running nothing (a replay sweep reads the store)."""
    from sufia.sweep.plan import load_plan

    plan = load_plan(sweep_file, _existing_store(store, index))
    if format == OutputFormat.json:
        print_json(plan.as_json())
        return
    from rich.table import Table

    table = Table(title=f"sweep {plan.id}: {len(plan.cells)} cells")
    for column in ("cell", "task", "variant", "seed", "model", "perception", "prompt", "perturbations", "repeat"):
        table.add_column(column, no_wrap=column == "cell")
    for c in plan.cells:
        table.add_row(c.key, c.task, c.variant or "-", str(c.seed), c.model or "as recorded", c.perception or "as recorded",
                      (c.prompt_sha256 or "")[:12] or "task's", str(len(c.perturbations)), str(c.repeat))
    console.print(table)


@sweep_app.command("status")
def status_command(sweep_file: Path = SWEEP_FILE, index: str | None = INDEX_OPTION, store: Path | None = STORE_OPTION,
                   format: OutputFormat = FORMAT_OPTION) -> None:
    """Where each planned cell of a sweep stands in the store, running nothing; exit 1 while some cell is not complete."""
    from sufia.sweep.execute import sweep_status
    from sufia.sweep.plan import load_plan

    opened = _existing_store(store, index)
    plan = load_plan(sweep_file, opened)
    status = sweep_status(plan, opened.index if opened is not None else None)
    if format == OutputFormat.json:
        print_json(status)
    else:
        from rich.table import Table

        table = Table(title=f"sweep {plan.id}: {status['complete']}/{status['count']} cells complete")
        for column in ("cell", "task", "variant", "seed", "model", "perception", "state", "attempts", "trial"):
            table.add_column(column, no_wrap=column in ("cell", "trial"))
        for c in status["cells"]:
            table.add_row(c["cell"], c["task"], c["variant"] or "-", str(c["seed"]), c["model"] or "as recorded",
                          c["perception"] or "as recorded", c["state"], str(c["attempts"]), c["trial_id"] or "-")
        console.print(table)
        console.print(", ".join(f"{state} {n}" for state, n in sorted(status["states"].items())), highlight=False)
    if status["complete"] < status["count"]:
        raise typer.Exit(1)


@sweep_app.command("run")
def run_command(
    sweep_file: Path = SWEEP_FILE,
    executor: Executor = typer.Option(Executor.local, "--executor", help="local (processes on this machine) or ray."),
    workers: int = typer.Option(1, "--workers", min=1, help="Local worker processes; with ray and no --ray-address, the CPUs of the local Ray instance."),
    ray_address: str | None = typer.Option(None, "--ray-address", help="Ray cluster: auto or ray://HOST:PORT (default: start a local Ray instance)."),
    index: str | None = INDEX_OPTION,
    store: Path | None = STORE_OPTION,
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """Run every cell of a sweep not yet recorded complete in the store."""
    from sufia.cli.workers import run_in_processes, start_pool_early

    if executor == Executor.local and workers > 1:
        start_pool_early()
    from sufia.store.store import Store
    from sufia.sweep.execute import COMPLETE_OUTCOMES, run_sweep
    from sufia.sweep.plan import load_plan

    plan = load_plan(sweep_file, _existing_store(store, index))  # bad input: nothing created or recorded
    if ray_address is not None and executor != Executor.ray:
        raise UsageError("--ray-address needs --executor ray")
    store_path = resolve_store(store)
    opened = Store.open(store_path, create=True, index_url=index)
    opened.require_writable("run a sweep")
    counts: dict[str, int] = {}

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[counts]}"),
                  TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=err_console.real) as progress:
        bar = progress.add_task(f"sweep {plan.name}", total=len(plan.cells), counts="")

        def started(to_run: int, skipped: int) -> None:
            if skipped:
                counts["already complete"] = skipped
            # Skipped cells count as done from the start, so the ETA measures only the cells run now.
            progress.reset(bar, total=len(plan.cells), completed=skipped, counts=_counts_text(counts))

        def finished(result: dict[str, Any]) -> None:
            counts[result["outcome"]] = counts.get(result["outcome"], 0) + 1
            progress.update(bar, advance=1, counts=_counts_text(counts))

        run = run_sweep(plan, opened, executor=executor.value, workers=workers, ray_address=ray_address,
                        pool=run_in_processes, on_start=started, on_result=finished)
    document = run.as_json()
    if format == OutputFormat.json:
        print_json(document)
    else:
        console.print(f"sweep {plan.id}: {len(plan.cells)} cells, {len(run.skipped)} already complete, "
                      f"{len(run.results)} run now {run.outcomes()}; store {store_path}", highlight=False)
    for result in run.results:
        if result["outcome"] not in COMPLETE_OUTCOMES:
            err_console.print(f"[bold red]cell {result['cell']}[/] ({result['task']} seed {result['seed']} {result['model']}): "
                              f"{result['outcome']}: {result.get('reason', '')}", highlight=False, soft_wrap=True)
    if run.stopped == "interrupted" or any(r["outcome"] == "interrupted" for r in run.results):
        raise typer.Exit(130)
    if run.stopped:
        err_console.print(f"[bold red]error:[/] sweep stopped: {run.stopped}", highlight=False, soft_wrap=True)
    if document["incomplete_cells"]:
        err_console.print(f"{document['incomplete_cells']} cell(s) without a complete trial: run the same command again to run them")
        raise typer.Exit(1)


def _existing_store(store: Path | None, index: str | None):
    """The store if it exists (a replay sweep selects its recorded trials there), else None."""
    from sufia.store.store import MARKER, Store

    path = resolve_store(store)
    return Store.open(path, index_url=index) if (path / MARKER).is_file() else None


def _counts_text(counts: dict[str, int]) -> str:
    return " ".join(f"{name} {n}" for name, n in sorted(counts.items()))


def register(app: typer.Typer) -> None:
    app.add_typer(sweep_app, name="sweep")
