"""What one row of a table is: a configuration, and the scenarios it holds once each.

A configuration is task x model x prompt (template sha256 and instruction) x perception x needle
variant. A counterfactual replay has its own configuration (another model, prompt or perception
module), so it lands in that row, never pooled with its original. A scenario is an original
trial with all its replays (linked by parent_id); within one row a scenario counts once, by its
earliest trial, so repeating a replay never narrows an interval.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from sufia.reports.failure import ClassifiedTrial
from sufia.store.summary import TrialSummary

SCRIPTED_LABEL = "scripted baseline"
DIMENSIONS = ("task", "model", "prompt", "perception", "variant")


def model_label(trial: TrialSummary) -> str:
    """The model's short name; the scripted planner is always labelled as the baseline it is."""
    if trial.imported:
        return f"{trial.model} (imported recording)"
    return f"{trial.model} ({SCRIPTED_LABEL})" if trial.scripted else trial.model


def prompt_label(trial: TrialSummary) -> str:
    """Template sha256 prefix, plus a hash of the instruction when it is not the task's default
    one (the default differs per task, yet it is the same prompt choice in every task)."""
    if trial.instruction in ("", _default_instruction(trial.task)):
        return trial.prompt_sha256[:8]
    return f"{trial.prompt_sha256[:8]}+{hashlib.sha256(trial.instruction.encode('utf-8')).hexdigest()[:6]}"


@lru_cache(maxsize=64)
def _default_instruction(task: str) -> str | None:
    from sufia.errors import UnknownName
    from sufia.tasks.base import get_task

    try:
        return get_task(task).instruction
    except UnknownName:  # a task not installed here: its trials show the instruction's hash
        return None


@dataclass(frozen=True, order=True)
class Configuration:
    task: str
    model: str
    prompt: str
    perception: str
    variant: str

    @classmethod
    def of(cls, trial: TrialSummary) -> Configuration:
        return cls(trial.task, model_label(trial), prompt_label(trial), trial.perception, trial.variant or "–")

    def without(self, dimension: str) -> tuple[str, ...]:
        return tuple(getattr(self, d) for d in DIMENSIONS if d != dimension)

    def as_json(self) -> dict[str, str]:
        return {d: getattr(self, d) for d in DIMENSIONS}


def scenario_of(trial: TrialSummary, by_id: dict[str, TrialSummary]) -> str:
    """The id of the original trial at the root of the trial's replay chain."""
    seen = set()
    while trial.parent_id and trial.parent_id in by_id and trial.id not in seen:
        seen.add(trial.id)
        trial = by_id[trial.parent_id]
    return trial.parent_id or trial.id


def once_per_scenario(trials: Iterable[ClassifiedTrial], by_id: dict[str, TrialSummary]) -> tuple[list[ClassifiedTrial], int]:
    """The earliest trial of each scenario (trials come oldest first), and how many repeats were dropped."""
    kept: dict[str, ClassifiedTrial] = {}
    dropped = 0
    for trial in trials:
        root = scenario_of(trial.summary, by_id)
        if root in kept:
            dropped += 1
        else:
            kept[root] = trial
    return list(kept.values()), dropped


def prompt_instructions(trials: Iterable[ClassifiedTrial]) -> dict[str, dict[str, Any]]:
    """prompt label -> template sha256 and instruction: the legend of the prompt column."""
    return {prompt_label(t.summary): {"template_sha256": t.summary.prompt_sha256, "instruction": t.summary.instruction}
            for t in trials}
