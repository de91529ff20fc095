"""`sufia replay`: exact, counterfactual and offline-perception replay."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from sufia.cli.common import FORMAT_OPTION, STORE_OPTION, OutputFormat, console, err_console, print_json, resolve_store
from sufia.errors import UsageError

FILTER_KEYS = ("task", "model", "outcome", "variant", "perception")


def parse_where(text: str) -> dict[str, str]:
    """'task=needle_lift model=gpt-4-turbo' -> {'task': 'needle_lift', 'model': 'gpt-4-turbo'}."""
    filters: dict[str, str] = {}
    for term in text.split():
        key, sep, value = term.partition("=")
        if not sep or not value:
            raise UsageError(f"--where terms are key=value separated by spaces; got {term!r}")
        if key not in FILTER_KEYS:
            raise UsageError(f"--where key {key!r} is not one of {', '.join(FILTER_KEYS)}")
        filters[key] = value
    if not filters:
        raise UsageError("--where needs at least one key=value term")
    return filters


def _replay_one(store_path: str, trial_id: str, options: dict) -> dict:
    from sufia.replay.runner import replay_trial
    from sufia.store.store import Store

    return replay_trial(Store.open(Path(store_path)), trial_id, **options).as_dict()


def replay(
    trial_id: str | None = typer.Argument(None, help="Trial to replay (or use --where)."),
    where: str | None = typer.Option(None, help="Replay every trial matching, e.g. \"task=needle_lift model=gpt-4-turbo\"."),
    model: str | None = typer.Option(None, help="'recorded' (default: exact replay) or a registry model name."),
    prompt: Path | None = typer.Option(None, exists=True, dir_okay=False, help="Another prompt template or instruction."),
    perception: str | None = typer.Option(None, help="Another perception module."),
    strict: bool = typer.Option(False, help="Refuse trials recorded with another scene or software version."),
    force: bool = typer.Option(False, help="With --strict: replay anyway."),
    offline: bool = typer.Option(False, help="With --perception: re-run perception on the recorded frames only."),
    workers: int = typer.Option(1, min=1, help="Parallel worker processes for --where batches."),
    cache: bool = typer.Option(False, help="Counterfactual: answer requests identical to stored ones from the store."),
    store: Path | None = STORE_OPTION,
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """Replay recorded trials and report what changed."""
    from sufia.store.store import Store

    if (trial_id is None) == (where is None):
        raise UsageError("give a trial id or --where FILTER (exactly one)")
    store_path = resolve_store(store)
    opened = Store.open(store_path)
    if trial_id is not None:
        opened.get(trial_id)  # unknown id -> clear error before any work
        ids = [trial_id]
    else:
        assert where is not None  # exactly one of the two, checked above
        ids = [t.id for t in opened.trials(where=parse_where(where)) if not t.imported and t.status == "complete" and t.parent_id is None]
        if not ids:
            raise UsageError(f"no recorded trials match --where {where!r}")
    if not offline:  # exact and counterfactual replays are recorded as new trials; --offline only reads
        opened.require_writable("record replays (--offline --perception P replays perception without writing)")
    if offline:
        if perception is None:
            raise UsageError("--offline replays perception only: give --perception MODULE")
        from sufia.replay.offline import offline_perception_replay

        offline_reports = [offline_perception_replay(opened, i, perception).as_dict() for i in ids]
        if format == OutputFormat.json:
            print_json({"offline": offline_reports})
        else:
            for r in offline_reports:
                console.print(f"{r['trial_id']}: {r['found']} found, {r['not_found']} not found, median error "
                              f"{_mm(r['median_error_m'])} vs ground truth ({r['perception']}; recorded with {r['recorded_perception']})")
        return
    options: dict[str, Any] = dict(model=model, prompt_path=prompt, perception=perception, strict=strict, force=force, cache=cache)
    reports: list[dict] = []
    if workers == 1 or len(ids) == 1:
        from sufia.replay.runner import replay_trial

        for index, i in enumerate(ids):
            err_console.print(f"replaying {i} ({index + 1}/{len(ids)})")
            reports.append(replay_trial(opened, i, **options).as_dict())
    else:
        from sufia.cli.workers import run_in_processes

        reports = run_in_processes(
            _replay_one, [(str(store_path), i, options) for i in ids], workers,
            lambda job, _report, done: err_console.print(f"replayed {job[1]} ({done}/{len(ids)})"))
        reports.sort(key=lambda r: r["original_id"])
    diverged = [r for r in reports if r["mode"] == "exact" and not r["identical"]]
    # A replay the infrastructure ended measured nothing (an exact replay that reproduced a
    # recorded endpoint failure is identical, and passes).
    ended_by_infrastructure = [r for r in reports if r["replay_outcome"] == "error" and not r["identical"]]
    if format == OutputFormat.json:
        print_json({"replays": reports})
    else:
        for r in reports:
            for warning in r["warnings"]:
                err_console.print(f"[yellow]warning:[/] {r['original_id']}: {warning}")
            if r["mode"] == "exact":
                console.print(f"{r['original_id']} -> {r['replay_id']}: " + ("identical" if r["identical"] else r["divergence"]["description"]))
            else:
                console.print(
                    f"{r['original_id']} -> {r['replay_id']}: {r['original_outcome']} -> {r['replay_outcome']} "
                    f"(changed {', '.join(r['changes'])}; initial state identical: {r['initial_state_identical']})"
                )
    for r in ended_by_infrastructure:
        err_console.print(f"[bold red]error:[/] replay {r['replay_id']} of {r['original_id']} was ended by the "
                          f"infrastructure: {r['replay_reason']}", highlight=False, soft_wrap=True)
    if diverged or ended_by_infrastructure:
        raise typer.Exit(1)


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{value * 1000:.2f} mm"


def register(app: typer.Typer) -> None:
    app.command("replay")(replay)
