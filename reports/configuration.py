"""What one row of a table is: a configuration, and the scenarios it holds once each.

A configuration is task x model x prompt (template sha256 and instruction) x perception x needle
variant. A counterfactual replay has its own configuration (another model, prompt or perception
module), so it lands in that row, never pooled with its original. A scenario is an original
trial with all its replays (linked by parent_id); within one row a scenario counts once, by its
earliest trial, so repeating a replay never narrows an interval.

The prompt label is the template sha256 prefix, plus a hash of the instruction when it is not the
task's default one (the default differs per task, yet it is the same prompt choice in every task).
queries.py computes the labels in SQL (and the scenarios, by a recursive walk up parent_id among
the selected trials) to group by them.
"""

from __future__ import annotations

from functools import lru_cache

from sufia.store.summary import TrialSummary

SCRIPTED_LABEL = "scripted baseline"
DIMENSIONS = ("task", "model", "prompt", "perception", "variant")


def model_label(trial: TrialSummary) -> str:
    """The model's short name; the scripted planner is always labelled as the baseline it is."""
    if trial.imported:
        return f"{trial.model} (imported recording)"
    return f"{trial.model} ({SCRIPTED_LABEL})" if trial.scripted else trial.model


@lru_cache(maxsize=64)
def default_instruction(task: str) -> str | None:
    """The task's own instruction (a prompt label shows no instruction hash for it); None for a task not installed here (its trials show the instruction's hash)."""
    from sufia.errors import UnknownName
    from sufia.tasks.base import get_task

    try:
        return get_task(task).instruction
    except UnknownName:
        return None
