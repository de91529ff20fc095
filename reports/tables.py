"""The report's tables, computed from classified trials (see failure.py for the rule).

Every table is a :class:`Table`: raw values per row (what ``--format json`` prints) and columns
that know how to render a row as text (what the other formats print). The renderers never
compute anything.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from sufia.reports.failure import ClassifiedTrial
from sufia.reports.stats import median_or_none, wilson_interval
from sufia.store.summary import TrialSummary

SCRIPTED_LABEL = "scripted baseline"


@dataclass(frozen=True)
class Column:
    key: str
    label: str
    render: Callable[[dict[str, Any]], str] | None = None
    align: str = "right"

    def text(self, row: dict[str, Any]) -> str:
        if self.render is not None:
            return self.render(row)
        value = row.get(self.key)
        if value is None:
            return "–"
        if isinstance(value, float):
            return f"{value:.3g}"
        return str(value)


@dataclass
class Table:
    name: str
    title: str
    columns: list[Column]
    rows: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "title": self.title,
            "columns": [{"key": c.key, "label": c.label} for c in self.columns],
            "rows": self.rows,
            "notes": self.notes,
        }


def model_label(trial: TrialSummary) -> str:
    """The model's short name; the scripted planner is always labelled as the baseline it is."""
    if trial.imported:
        return f"{trial.model} (imported recording)"
    return f"{trial.model} ({SCRIPTED_LABEL})" if trial.scripted else trial.model


# ---- aggregate statistics of one group ---------------------------------------------------------

def group_stats(trials: Iterable[ClassifiedTrial]) -> dict[str, Any]:
    """n, successes, Wilson 95 % interval, failure counts, planning steps and cost of a group."""
    trials = list(trials)
    counted = [t for t in trials if t.counted]
    n = len(counted)
    successes = sum(1 for t in counted if t.success)
    low, high = wilson_interval(successes, n)
    steps = [t.summary.planning_steps for t in counted]
    llm_calls = sum(t.summary.llm_calls for t in counted)
    latency = sum(t.summary.llm_latency_s for t in counted)
    return {
        "n": n,
        "successes": successes,
        "success_rate": successes / n if n else None,
        "ci_low": low,
        "ci_high": high,
        "planning_steps_min": min(steps) if steps else None,
        "planning_steps_max": max(steps) if steps else None,
        "planning_failures": sum(1 for t in counted if t.final == "planning"),
        "execution_failures": sum(1 for t in counted if t.final == "execution"),
        "handed_back": sum(1 for t in counted if t.final == "handed_back"),
        "excluded": len(trials) - n,
        "llm_calls": llm_calls,
        "tokens": sum(t.summary.prompt_tokens + t.summary.completion_tokens for t in counted),
        "llm_latency_per_call_s": latency / llm_calls if llm_calls else None,
        "wall_time_median_s": median_or_none([t.summary.wall_time_s for t in counted]),
        "reviewed": sum(1 for t in trials if t.annotation is not None),
    }


def _rate(row: dict[str, Any]) -> str:
    if not row["n"]:
        return "–"
    return f"{100 * row['success_rate']:.0f} % ({row['successes']}/{row['n']})"


def _interval(row: dict[str, Any]) -> str:
    if not row["n"]:
        return "–"
    return f"{100 * row['ci_low']:.1f}–{100 * row['ci_high']:.1f} %"


def _steps(row: dict[str, Any]) -> str:
    low, high = row["planning_steps_min"], row["planning_steps_max"]
    if low is None:
        return "–"
    return str(low) if low == high else f"{low} - {high}"


def _seconds(key: str) -> Callable[[dict[str, Any]], str]:
    def render(row: dict[str, Any]) -> str:
        value = row.get(key)
        return "–" if value is None else f"{value:.2f} s"

    return render


COST_COLUMNS = [
    Column("llm_calls", "LLM calls"),
    Column("tokens", "Tokens"),
    Column("llm_latency_per_call_s", "LLM latency / call", _seconds("llm_latency_per_call_s")),
    Column("wall_time_median_s", "Wall time (median)", _seconds("wall_time_median_s")),
]


# ---- the tables --------------------------------------------------------------------------------

def table_by_task(trials: list[ClassifiedTrial]) -> Table:
    """The paper's Table I: one row per task (and model, so that a baseline is never mixed in)."""
    groups: dict[tuple[str, str], list[ClassifiedTrial]] = defaultdict(list)
    for trial in trials:
        groups[(trial.summary.task, model_label(trial.summary))].append(trial)
    rows = [{"task": task, "model": model, **group_stats(members)} for (task, model), members in sorted(groups.items())]
    columns = [
        Column("task", "Experiment", align="left"),
        Column("model", "Model", align="left"),
        Column("success_rate", "Success rate", _rate),
        Column("ci_low", "95 % Wilson CI", _interval),
        Column("planning_steps_min", "Planning steps", _steps),
        Column("planning_failures", "(P)"),
        Column("execution_failures", "(E)"),
        Column("handed_back", "Handed back"),
        Column("excluded", "Excluded"),
        *COST_COLUMNS,
    ]
    notes = [
        "(P) planning and (E) execution failures, classified by the rule below; reviewer annotations override it.",
        "Excluded: interrupted or incomplete trials, or trials a reviewer excluded; not counted in n.",
    ]
    return Table("by_task", "Success rate and planning steps per task (Table I)", columns, rows, notes)


def _cell(row: dict[str, Any], key: str) -> str:
    cell = row.get(key)
    if not cell or not cell["n"]:
        return "–"
    return f"{cell['successes']} / {cell['n']}"


def matrix_table(
    trials: list[ClassifiedTrial],
    name: str,
    title: str,
    row_label: str,
    row_key: Callable[[TrialSummary], str],
    col_key: Callable[[TrialSummary], str],
    with_cost: bool = True,
) -> Table:
    """Successes / n for every (row, column) pair, plus totals (and cost) per row."""
    by_row: dict[str, list[ClassifiedTrial]] = defaultdict(list)
    col_names: set[str] = set()
    for trial in trials:
        by_row[row_key(trial.summary)].append(trial)
        col_names.add(col_key(trial.summary))
    cols = sorted(col_names)
    rows = []
    for row_name, members in sorted(by_row.items()):
        row: dict[str, Any] = {"row": row_name}
        for col in cols:
            stats = group_stats(t for t in members if col_key(t.summary) == col)
            row[col] = {k: stats[k] for k in ("n", "successes", "success_rate", "ci_low", "ci_high")}
        row.update(group_stats(members))
        rows.append(row)
    columns = [Column("row", row_label, align="left")]
    columns += [Column(col, col, (lambda r, c=col: _cell(r, c))) for col in cols]
    columns.append(Column("success_rate", "All", _rate))
    columns.append(Column("ci_low", "95 % Wilson CI", _interval))
    if with_cost:
        columns += COST_COLUMNS
    return Table(name, title, columns, rows, ["Cells are successes / n."])


def table_by_variant(trials: list[ClassifiedTrial]) -> Table:
    """The paper's Table II: needle variant x perception module."""
    with_variant = [t for t in trials if t.summary.variant is not None]
    table = matrix_table(
        with_variant, "by_variant", "Successes per needle variant and perception module (Table II)",
        "Perception module", lambda s: s.perception, lambda s: s.variant or "", with_cost=False,
    )
    if len(with_variant) < len(trials):
        table.notes.append(f"{len(trials) - len(with_variant)} trial(s) of tasks without variants are not shown.")
    return table


def table_by_model(trials: list[ClassifiedTrial]) -> Table:
    return matrix_table(trials, "by_model", "Model comparison (models x tasks)", "Model", model_label, lambda s: s.task)


def table_by_perception(trials: list[ClassifiedTrial]) -> Table:
    return matrix_table(
        trials, "by_perception", "Perception modules x tasks", "Perception module", lambda s: s.perception, lambda s: s.task
    )


def trials_table(trials: list[ClassifiedTrial]) -> Table:
    """One row per trial: what the classification is and which rule or reviewer decided it."""
    rows = []
    for trial in trials:
        s, note = trial.summary, trial.annotation
        rows.append({
            "id": s.id, "task": s.task, "model": model_label(s), "seed": s.seed, "variant": s.variant,
            "perception": s.perception, "outcome": s.outcome, "classification": trial.final,
            "decided_by": f"{note['reviewer']} ({note['verdict']}, {note['created_at'][:19]})" if note else f"rule {trial.rule}",
            "reason": s.reason,
        })
    columns = [Column(key, label, align="left") for key, label in (
        ("id", "Trial"), ("task", "Task"), ("model", "Model"), ("seed", "Seed"), ("variant", "Variant"),
        ("perception", "Perception"), ("outcome", "Outcome"), ("classification", "Classification"),
        ("decided_by", "Decided by"), ("reason", "Recorded reason"))]
    return Table("trials", "Trials", columns, rows)


TABLE_BUILDERS: dict[str, Callable[[list[ClassifiedTrial]], Table]] = {
    "task": table_by_task,
    "model": table_by_model,
    "variant": table_by_variant,
    "perception": table_by_perception,
}
