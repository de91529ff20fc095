"""`sufia trial run`: run batches of trials and record each one."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from sufia.cli.common import FORMAT_OPTION, STORE_OPTION, OutputFormat, console, err_console, print_json, resolve_store
from sufia.errors import UsageError
from sufia.store.errors import StoreIOError
from sufia.store.video import DEFAULT_VIDEO_RATE_HZ

SUMMARY_FIELDS = (
    "id", "task", "seed", "variant", "model", "success", "outcome", "failure_mode",
    "planning_steps", "llm_calls", "sim_time_s", "wall_time_s",
)


def trial_json(summary) -> dict:
    data = summary.model_dump()
    out = {key: data[key] for key in SUMMARY_FIELDS}
    if data["outcome"] == "error":  # why the infrastructure ended it
        out["reason"] = data["reason"]
    return out


def report_infrastructure_errors(trials: list[dict]) -> None:
    """One line per trial the infrastructure ended, then exit 1: the batch did not measure the model.
    A batch the surgeon interrupted (Ctrl-C) exits 130, as any interrupted command does."""
    failed = [t for t in trials if t["outcome"] == "error"]
    for t in failed:
        err_console.print(f"[bold red]error:[/] trial {t['id']}: {t.get('reason', 'infrastructure error')}",
                          highlight=False, soft_wrap=True)
    if any(t["outcome"] == "interrupted" for t in trials):
        raise typer.Exit(130)
    if failed:
        raise typer.Exit(1)


def batch_summary(trials: list[dict]) -> dict:
    """Counts of a batch; trials ended by the infrastructure (outcome error) are not in n."""
    errors = [t for t in trials if t["outcome"] == "error"]
    n = len(trials) - len(errors)
    successes = sum(1 for t in trials if t["success"])
    outcomes: dict[str, int] = {}
    for t in trials:
        outcomes[t["outcome"]] = outcomes.get(t["outcome"], 0) + 1
    return {
        "n": n,
        "successes": successes,
        "success_rate": successes / n if n else None,
        "outcomes": outcomes,
        "infrastructure_errors": len(errors),
        "planning_failures": sum(1 for t in trials if t["failure_mode"] == "planning"),
        "execution_failures": sum(1 for t in trials if t["failure_mode"] == "execution"),
    }


def _ask_surgeon(reason: str) -> str:
    err_console.print(f"[bold yellow]Control handed back to you:[/] {reason}")
    err_console.print("Type a follow-up instruction for the assistant, or press Enter to end the trial: ", end="")
    try:
        return input()
    except EOFError:
        return ""


def _run_one(spec, store_path: str, cache: bool) -> dict:
    """Runs in a worker process (spawned, so MuJoCo's GL context is never shared)."""
    from sufia.runner import run_trial
    from sufia.store.store import Store

    store = Store.open(Path(store_path), create=True)
    return trial_json(run_trial(spec, store, backend=cached_backend(spec.model, spec.task, store) if cache else None))


def cached_backend(model: str, task: str, store):
    """The model's backend (for a trial of ``task``) behind the store's response cache (--cache)."""
    from sufia.llm.registry import make_backend
    from sufia.replay.cache import CachingBackend, store_lookup

    return CachingBackend(make_backend(model, task=task), store_lookup(store))


def check_scene_context_model(name: str) -> None:
    """A --scene-context model must exist and take images; anything else is a usage error before a trial runs."""
    from sufia.llm.providers import load_provider
    from sufia.llm.registry import get_model_spec

    spec = get_model_spec(name)
    if spec.provider == "recorded" or not load_provider(spec.provider).takes_images:
        raise UsageError(f"--scene-context {name!r}: provider {spec.provider!r} does not take images; "
                         "name a vision model served by an OpenAI-compatible endpoint (sufia models)")


def parse_perturbations(values: list[str]) -> tuple[dict, ...]:
    perturbations = []
    for value in values:
        try:
            item = json.loads(value)
        except json.JSONDecodeError as exc:
            raise UsageError(f"--perturb must be a JSON object, e.g. '{{\"kind\": \"hide_object\", \"object\": \"needle\"}}'; got {value!r} ({exc})") from None
        if not isinstance(item, dict) or "kind" not in item:
            raise UsageError(f"--perturb must be a JSON object with a 'kind'; got {value!r}")
        perturbations.append(item)
    return tuple(perturbations)


def run(
    task: str = typer.Option("needle_lift", help="Task name: needle_lift, needle_handover, vessel_dilation, shunt_insertion or an installed plugin (sufia plugins)."),
    model: str = typer.Option("reference", help="Model registry name; 'reference' is the scripted baseline (offline)."),
    trials: int = typer.Option(1, min=1, help="Number of trials; seeds are seed, seed+1, ..."),
    seed: int = typer.Option(0, help="Seed of the first trial."),
    variant: str | None = typer.Option(None, help="Needle variant N1-N5 (needle tasks)."),
    perception: str = typer.Option("sim-segmentation", help="Perception module: sim-segmentation, color, learned, onnx:PATH (docs/perception-onnx.md) or an installed plugin."),
    prompt: Path | None = typer.Option(None, exists=True, dir_okay=False, help="Prompt template or instruction file."),
    surgeon: str = typer.Option("scripted", help="scripted (hand-back ends the trial) or interactive."),
    perturb: list[str] = typer.Option([], help="Perturbation as JSON, repeatable (see docs)."),
    video_rate: float = typer.Option(DEFAULT_VIDEO_RATE_HZ, "--video-rate", min=0.0, max=50.0,
                                     help="Endoscope video frames (JPEG, /camera/video/compressed) per simulated second; "
                                          "0 records none."),
    workers: int = typer.Option(1, min=1, help="Parallel worker processes."),
    cache: bool = typer.Option(False, help="Answer requests identical to stored ones from the store (no LLM call)."),
    grasp: str = typer.Option("weld", help="Grasp mode: weld (the antipodal rule, default) or friction (stiff contacts, slower)."),
    scene_context: str | None = typer.Option(
        None, "--scene-context", metavar="MODEL",
        help="Vision model that describes the endoscope image before planning: a registry name (`sufia models`) "
             "of an OpenAI-compatible endpoint, added like any --model ($SUFIA_MODELS). Its description goes into "
             "the prompt (docs/scene-context.md)."),
    store: Path | None = STORE_OPTION,
    format: OutputFormat = FORMAT_OPTION,
) -> None:
    """Run trials of a task and record each one to the store."""
    if workers > 1 and trials > 1:
        from sufia.cli.workers import start_pool_early

        start_pool_early()
    from sufia.llm.registry import get_model_spec
    from sufia.perception.base import get_perception
    from sufia.runner import TrialSpec
    from sufia.store.store import Store
    from sufia.tasks.base import get_task

    if surgeon not in ("scripted", "interactive"):
        raise UsageError(f"--surgeon must be 'scripted' or 'interactive', got {surgeon!r}")
    if surgeon == "interactive" and workers > 1:
        raise UsageError("--surgeon interactive needs --workers 1 (one person at one terminal)")
    get_task(task).resolve_variant(variant)
    if get_model_spec(model).provider == "recorded":
        raise UsageError("model 'recorded' serves a recorded trial's answers: use `sufia replay ID`")
    if perception.startswith("onnx:"):  # recorded absolute, so a replay from elsewhere finds the same file
        perception = "onnx:" + str(Path(perception[len("onnx:"):]).expanduser().resolve())
    get_perception(perception)
    if scene_context is not None:
        check_scene_context_model(scene_context)
    from sufia.sim.grasp import grasp_rule_name

    grasp_rule_name(grasp)  # an unknown mode is a usage error before anything runs
    store_path = resolve_store(store)
    opened = Store.open(store_path, create=True)
    opened.require_writable("record trials")
    specs = [
        TrialSpec(task=task, seed=seed + i, variant=variant, model=model, perception=perception, prompt_path=prompt,
                  surgeon=surgeon, perturbations=parse_perturbations(perturb), video_rate_hz=video_rate,
                  grasp=grasp, scene_context=scene_context)
        for i in range(trials)
    ]
    results: list[dict] = []
    try:
        _run_batch(specs, opened, store_path, results, surgeon, model, cache, workers, task, trials)
    except StoreIOError:
        # The disk failed: the trial in progress stays 'incomplete' in the store; report those that finished.
        if format == OutputFormat.json:
            results.sort(key=lambda t: t["seed"])
            print_json({"trials": results, "summary": batch_summary(results)})
        else:
            for t in results:
                console.print(f"finished: {t['id']} seed {t['seed']} {t['outcome']}", highlight=False)
        raise
    results.sort(key=lambda t: t["seed"])
    document: dict[str, Any] = {"trials": results, "summary": batch_summary(results)}
    if format == OutputFormat.json:
        print_json(document)
        report_infrastructure_errors(results)
        return
    from rich.table import Table

    table = Table(title=f"{task} — model {model}" + (" (scripted baseline, not an LLM)" if model == "reference" else ""))
    table.add_column("id", no_wrap=True, min_width=32)  # the handle for show/replay/audit: never cut
    table.add_column("seed", justify="right")
    table.add_column("outcome", no_wrap=True)
    for column in ("steps", "LLM", "sim s", "wall s"):
        table.add_column(column, justify="right")
    for t in results:
        outcome = t["outcome"] + (f"/{t['failure_mode']}" if t["failure_mode"] else "")
        table.add_row(t["id"], str(t["seed"]), outcome, str(t["planning_steps"]), str(t["llm_calls"]),
                      f"{t['sim_time_s']:.1f}", f"{t['wall_time_s']:.1f}")
    console.print(table)
    s = document["summary"]
    console.print(f"{s['successes']}/{s['n']} succeeded; outcomes {s['outcomes']}; store {store_path}")
    report_infrastructure_errors(results)


def _run_batch(specs, opened, store_path, results: list[dict], surgeon: str, model: str, cache: bool, workers: int,
               task: str, trials: int) -> None:
    """Run the specs, appending each finished trial's JSON to ``results`` as it finishes."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sufia.cli.workers import run_in_processes

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err_console.real, transient=True,
                  disable=surgeon == "interactive") as progress:  # a live bar would hide the surgeon's prompt
        bar = progress.add_task(f"{task} x{trials} ({model})", total=trials)
        if workers == 1:
            from sufia.runner import run_trial

            for spec in specs:
                ask = _ask_surgeon if surgeon == "interactive" else None
                backend = cached_backend(model, task, opened) if cache else None
                results.append(trial_json(run_trial(spec, opened, ask_surgeon=ask, backend=backend)))
                progress.advance(bar)
                if results[-1]["outcome"] == "interrupted":  # Ctrl-C: the surgeon took over; stop the batch
                    err_console.print(f"interrupted: {len(specs) - len(results)} trial(s) not run")
                    break
        else:
            # At most `workers` trials in flight, so that after a disk failure no new trial starts.
            # Collected as each finishes, so the caller still has them when a disk error is raised.
            def finished(_job, result: dict, _count: int) -> None:
                results.append(result)
                progress.advance(bar)

            run_in_processes(_run_one, [(spec, str(store_path), cache) for spec in specs], workers, finished,
                             stop_on=StoreIOError)


def register(app: typer.Typer) -> None:
    from sufia.cli.trial import trial_app

    trial_app.command("run")(run)
