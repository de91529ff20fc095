"""A sweep file (TOML) read into its plan: the cells of the grid, each a trial to run once.

Every axis is a list; the cells are their product, times ``repeats``. The plan is normalized
(defaults filled in, prompt files named by their content's sha256) before it is hashed, so the same
grid always has the same sweep id and the same cell keys: that is what lets a re-run skip the
cells already recorded complete.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sufia.errors import UsageError
from sufia.store.video import DEFAULT_VIDEO_RATE_HZ

PLAN_VERSION = 1  # of the normalized plan; part of the hash, so bump it when a cell's meaning changes
AXES = ("tasks", "variants", "seeds", "models", "prompts", "perception", "perturbations", "surgeon", "grasp")
OPTIONS = ("name", "repeats", "video_rate", "replay")
# A replay sweep takes its scenarios from the recorded originals that ``replay`` selects.
REPLAY_AXES = ("models", "prompts", "perception")
SURGEON_MODES = ("scripted", "interactive")


@dataclass(frozen=True)
class Cell:
    """One trial of the grid: ``key`` names it inside its sweep."""

    key: str
    task: str
    seed: int
    variant: str | None
    model: str | None
    """None in a replay cell: the recorded model (with no other change, an exact replay)."""
    prompt: str | None
    """Absolute path of the prompt file, or None for the task's own."""
    prompt_sha256: str | None
    perception: str | None
    perturbations: tuple[dict, ...]
    surgeon: str
    grasp: str
    repeat: int
    video_rate_hz: float
    replay_of: str | None = None
    """A replay cell: the recorded trial it replays (its scenario, task, seed and variant)."""

    def as_json(self) -> dict[str, Any]:
        return {"key": self.key, "task": self.task, "seed": self.seed, "variant": self.variant, "model": self.model,
                "prompt": self.prompt, "prompt_sha256": self.prompt_sha256, "perception": self.perception,
                "perturbations": [dict(p) for p in self.perturbations], "surgeon": self.surgeon, "grasp": self.grasp,
                "repeat": self.repeat, "video_rate_hz": self.video_rate_hz, "replay_of": self.replay_of}

    def spec(self, sweep_id: str):
        """The TrialSpec that runs this cell, marked with its sweep and cell (recorded in the header)."""
        from sufia.runner import TrialSpec

        assert self.model is not None and self.perception is not None, "a replay cell runs through replay_trial"
        return TrialSpec(task=self.task, seed=self.seed, variant=self.variant, model=self.model, perception=self.perception,
                         prompt_path=Path(self.prompt) if self.prompt else None, surgeon=self.surgeon,
                         perturbations=self.perturbations, grasp=self.grasp, video_rate_hz=self.video_rate_hz,
                         sweep={"id": sweep_id, "cell": self.key})


@dataclass(frozen=True)
class SweepPlan:
    id: str
    name: str
    cells: tuple[Cell, ...]
    normalized: dict[str, Any]
    """The plan as hashed (axes with defaults filled in): what the index records of the sweep."""

    def as_json(self) -> dict[str, Any]:
        return {"id": self.id, "name": self.name, "count": len(self.cells), "cells": [c.as_json() for c in self.cells]}


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def _list(table: dict[str, Any], key: str, default: list[Any], source: Path) -> list[Any]:
    value = table.get(key, default)
    if not isinstance(value, list) or not value:
        raise UsageError(f"{source}: sweep.{key} must be a non-empty list, got {value!r}")
    return value


def load_plan(path: Path, store=None) -> SweepPlan:
    """The plan of the sweep file at ``path``; bad input is a UsageError naming the key. A replay
    sweep selects its originals in ``store``."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise UsageError(f"sweep file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"sweep file {path} is unreadable: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"sweep file {path} is not valid TOML: {exc}") from None
    return plan_from_table(document, path, store)


def _prompt_files(table: dict[str, Any], source: Path, default: list[Any]) -> list[tuple[str | None, str | None]]:
    """(absolute path, sha256 of the content) of each prompt file; (None, None) for the default."""
    prompts: list[tuple[str | None, str | None]] = []
    for prompt in _list(table, "prompts", default, source):
        if prompt is None:
            prompts.append((None, None))
            continue
        if not isinstance(prompt, str):
            raise UsageError(f"{source}: sweep.prompts must be file paths, got {prompt!r}")
        file = (source.parent / prompt).resolve()
        try:
            prompts.append((str(file), hashlib.sha256(file.read_bytes()).hexdigest()))
        except OSError as exc:
            raise UsageError(f"{source}: prompt file {prompt!r} is unreadable: {exc.strerror or exc}") from None
    return prompts


def _replay_plan(table: dict[str, Any], source: Path, store, name: str, repeats: int) -> SweepPlan:
    """Recorded originals matching ``replay`` (trial fields, as `replay --where`) × models × prompts × perception."""
    from sufia.llm.registry import get_model_spec
    from sufia.perception.base import get_perception

    filters = table["replay"]
    if not isinstance(filters, dict) or not filters or not all(isinstance(v, str | int | bool) for v in filters.values()):
        raise UsageError(f"{source}: sweep.replay selects recorded trials by their fields, e.g. "
                         f"replay = {{task = \"needle_lift\", model = \"reference\"}}; got {filters!r}")
    fixed = sorted(set(table) & (set(AXES) - set(REPLAY_AXES)))
    if fixed:
        raise UsageError(f"{source}: a replay sweep takes {fixed[0]} from the recorded trials; leave sweep.{fixed[0]} out")
    if store is None:
        raise UsageError(f"{source}: a replay sweep replays recorded trials: no store found (give --store)")
    originals = sorted(t.id for t in store.trials(where=filters)
                       if not t.imported and t.status == "complete" and t.parent_id is None)
    models = _list(table, "models", [None], source)
    for model in models:
        if model is not None:
            get_model_spec(model)
    perception = _list(table, "perception", [None], source)
    for module in perception:
        get_perception(module)
    prompts = _prompt_files(table, source, [None])
    normalized = {"version": PLAN_VERSION, "name": name, "replay": dict(sorted(filters.items())),
                  "models": models, "prompts": [sha for _path, sha in prompts], "perception": perception, "repeats": repeats}
    sweep_id = f"{name}-{hashlib.sha256(_canonical(normalized).encode()).hexdigest()[:12]}"
    cells = []
    for original in originals:
        summary = store.get(original)
        for model, (prompt, prompt_sha), module, repeat in itertools.product(
                dict.fromkeys(models), dict.fromkeys(prompts), dict.fromkeys(perception), range(repeats)):
            identity = {"replay_of": original, "model": model, "prompt_sha256": prompt_sha, "perception": module, "repeat": repeat}
            key = hashlib.sha256(_canonical(identity).encode()).hexdigest()[:16]
            cells.append(Cell(key=key, task=summary.task, seed=summary.seed, variant=summary.variant, model=model,
                              prompt=prompt, prompt_sha256=prompt_sha, perception=module, perturbations=(), surgeon="scripted",
                              grasp="weld", repeat=repeat, video_rate_hz=0.0, replay_of=original))
    return SweepPlan(id=sweep_id, name=name, cells=tuple(cells), normalized=normalized)


def plan_from_table(document: dict[str, Any], source: Path, store=None) -> SweepPlan:
    from sufia.llm.registry import get_model_spec
    from sufia.perception.base import get_perception
    from sufia.sim.grasp import grasp_rule_name
    from sufia.tasks.base import get_task

    extra = set(document) - {"sweep"}
    if extra or not isinstance(document.get("sweep"), dict):
        raise UsageError(f"{source}: a sweep file holds one table, sweep" + (f"; unexpected {sorted(extra)}" if extra else ""))
    table = document["sweep"]
    unknown = sorted(set(table) - set(AXES) - set(OPTIONS))
    if unknown:
        raise UsageError(f"{source}: unknown key sweep.{unknown[0]}; valid: {', '.join(OPTIONS + AXES)}")
    name = table.get("name")
    if not isinstance(name, str) or not name.strip():
        raise UsageError(f"{source}: sweep.name must be a non-empty string")
    repeats = table.get("repeats", 1)
    if not isinstance(repeats, int) or isinstance(repeats, bool) or repeats < 1:
        raise UsageError(f"{source}: sweep.repeats must be a whole number ≥ 1, got {repeats!r}")
    video_rate = table.get("video_rate", DEFAULT_VIDEO_RATE_HZ)
    if not isinstance(video_rate, int | float) or isinstance(video_rate, bool) or not 0 <= video_rate <= 50:
        raise UsageError(f"{source}: sweep.video_rate must be a number from 0 to 50, got {video_rate!r}")
    if "replay" in table:
        return _replay_plan(table, source, store, name, repeats)

    tasks = _list(table, "tasks", [], source)
    for task in tasks:
        get_task(task)
    variants = _list(table, "variants", [None], source)
    seeds = _list(table, "seeds", [0], source)
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise UsageError(f"{source}: sweep.seeds must be whole numbers, got {seeds!r}")
    models = _list(table, "models", ["reference"], source)
    for model in models:
        if get_model_spec(model).provider == "recorded":
            raise UsageError(f"{source}: model 'recorded' serves a recorded trial's answers; a sweep runs new trials")
    perception = _list(table, "perception", ["sim-segmentation"], source)
    for module in perception:
        get_perception(module)
    surgeon = _list(table, "surgeon", ["scripted"], source)
    for mode in surgeon:
        if mode not in SURGEON_MODES:
            raise UsageError(f"{source}: sweep.surgeon must be among {', '.join(SURGEON_MODES)}, got {mode!r}")
    if "interactive" in surgeon:
        raise UsageError(f"{source}: a sweep runs unattended: surgeon 'interactive' needs `sufia trial run`")
    grasp = _list(table, "grasp", ["weld"], source)
    for mode in grasp:
        grasp_rule_name(mode)
    perturbations = _list(table, "perturbations", [[]], source)
    for item in perturbations:
        if not isinstance(item, list) or not all(isinstance(p, dict) and "kind" in p for p in item):
            raise UsageError(f"{source}: sweep.perturbations is a list of perturbation sets, each a list of tables "
                             f"with a 'kind' (e.g. [[], [{{kind = \"hide_object\", object = \"needle\"}}]]); got {item!r}")
    prompts = _prompt_files(table, source, [None])

    normalized = {"version": PLAN_VERSION, "name": name, "tasks": tasks, "variants": variants, "seeds": seeds,
                  "models": models, "prompts": [sha for _path, sha in prompts], "perception": perception,
                  "perturbations": perturbations, "surgeon": surgeon, "grasp": grasp, "repeats": repeats,
                  "video_rate": float(video_rate)}
    sweep_id = f"{name}-{hashlib.sha256(_canonical(normalized).encode()).hexdigest()[:12]}"
    cells = []
    seen: set[str] = set()
    for task_name in tasks:
        task = get_task(task_name)
        # A task without needle variants has one cell where another has one per variant.
        task_variants = [task.resolve_variant(v) for v in variants] if task.variants else [None]
        for variant, seed, model, (prompt, prompt_sha), module, perturb, mode, grip, repeat in itertools.product(
                dict.fromkeys(task_variants), seeds, models, prompts, perception, perturbations, surgeon, grasp, range(repeats)):
            identity = {"task": task_name, "variant": variant, "seed": seed, "model": model, "prompt_sha256": prompt_sha,
                        "perception": module, "perturbations": perturb, "surgeon": mode, "grasp": grip, "repeat": repeat,
                        "video_rate_hz": float(video_rate)}
            key = hashlib.sha256(_canonical(identity).encode()).hexdigest()[:16]
            if key in seen:  # the same value twice in one axis
                continue
            seen.add(key)
            cells.append(Cell(key=key, task=task_name, seed=seed, variant=variant, model=model, prompt=prompt,
                              prompt_sha256=prompt_sha, perception=module, perturbations=tuple(perturb), surgeon=mode,
                              grasp=grip, repeat=repeat, video_rate_hz=float(video_rate)))
    return SweepPlan(id=sweep_id, name=name, cells=tuple(cells), normalized=normalized)
