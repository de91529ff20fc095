"""The report's tables, assembled from the counts the index's database returns (queries.py;
see failure.py for the classification rule and configuration.py for what a row is).

Every table is a :class:`Table`: raw values per row (what ``--format json`` prints) and columns
that know how to render a row as text (what the other formats print). The renderers never
compute anything.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from sufia.reports.configuration import SCRIPTED_LABEL, model_label
from sufia.reports.failure import ClassifiedTrial
from sufia.reports.queries import CONFIGURATION, DIMENSION_COLUMNS, ConfigurationCounts, GroupCounts, ReportQueries
from sufia.reports.stats import wilson_interval
from sufia.reports.taxonomy import CATEGORY_LABELS

__all__ = ["SCRIPTED_LABEL", "TABLE_BUILDERS", "Column", "Table", "group_stats", "model_label"]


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


# ---- aggregate statistics of one group ---------------------------------------------------------

def group_stats(group: GroupCounts) -> dict[str, Any]:
    """n, successes, Wilson 95 % interval, failure counts, planning steps and cost of a group."""
    n, successes = group.n, group.successes
    low, high = wilson_interval(successes, n)
    return {
        "n": n,
        "successes": successes,
        "success_rate": successes / n if n else None,
        "ci_low": low,
        "ci_high": high,
        "planning_steps_min": group.steps_min,
        "planning_steps_max": group.steps_max,
        "planning_failures": group.planning,
        "execution_failures": group.execution,
        "handed_back": group.handed_back,
        "excluded": group.trials - n,
        "excluded_causes": dict(sorted(group.excluded_causes.items())),
        "llm_calls": group.llm_calls,
        "tokens": group.tokens,
        "llm_latency_per_call_s": group.latency_s / group.llm_calls if group.llm_calls else None,
        "wall_time_median_s": group.wall_median_s,
        "reviewed": group.reviewed,
    }


def _rate(row: dict[str, Any]) -> str:
    if not row["n"]:
        return "–"
    return f"{100 * row['success_rate']:.0f} % ({row['successes']}/{row['n']})"


def _excluded(row: dict[str, Any]) -> str:
    causes = row.get("excluded_causes") or {}
    if not row["excluded"]:
        return "0"
    return f"{row['excluded']} (" + ", ".join(f"{cause} {n}" if len(causes) > 1 else cause for cause, n in causes.items()) + ")"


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

def _repeats_note(counts: ConfigurationCounts) -> list[str]:
    if not counts.repeats_dropped:
        return []
    return [f"{counts.repeats_dropped} repeated trial(s) of a scenario already counted in the same row are left out "
            "(a scenario counts once per row: its earliest trial)."]


def _prompt_legend(counts: ConfigurationCounts) -> list[str]:
    return [f"Prompt {label}: template sha256 {v['template_sha256'][:12]}…, instruction {v['instruction']!r}"
            for label, v in sorted(counts.prompts.items())]


CONFIG_COLUMNS = {
    "task": Column("task", "Experiment", align="left"),
    "model": Column("model", "Model", align="left"),
    "prompt": Column("prompt", "Prompt", align="left"),
    "perception": Column("perception", "Perception", align="left"),
    "variant": Column("variant", "Variant", align="left"),
}


def table_by_task(queries: ReportQueries) -> Table:
    """The paper's Table I: one row per configuration (task x model x prompt x perception x variant)."""
    counts = queries.configurations()
    rows = [{"task": k[0], "model": k[1], "prompt": k[2], "perception": k[3], "variant": k[4], **group_stats(group)}
            for k, group in sorted(counts.groups.items())]
    # Task and model always; prompt, perception and variant where they vary (else one note says them).
    shown = [d for d in CONFIG_COLUMNS if d in ("task", "model") or len({r[d] for r in rows}) > 1]
    constant = [d for d in CONFIG_COLUMNS if d not in shown and rows]
    columns = [
        *(CONFIG_COLUMNS[d] for d in shown),
        Column("success_rate", "Success rate", _rate),
        Column("ci_low", "95 % Wilson CI", _interval),
        Column("planning_steps_min", "Planning steps", _steps),
        Column("planning_failures", "(P)"),
        Column("execution_failures", "(E)"),
        Column("handed_back", "Handed back"),
        Column("excluded", "Excluded", _excluded),
        *COST_COLUMNS,
    ]
    notes = [
        "One row per configuration: task x model x prompt (template and instruction) x perception x variant.",
        "(P) planning and (E) execution failures, classified by the rule below; reviewer annotations override it.",
        "Excluded: interrupted or incomplete trials, trials a reviewer excluded, and trials ended by the "
        "infrastructure (the LLM endpoint failed; cause in brackets); not counted in n.",
        *_repeats_note(counts),
        *_prompt_legend(counts),
    ]
    if constant:
        notes.insert(1, "Same in every row: " + ", ".join(f"{d} {rows[0][d]}" for d in constant) + ".")
    return Table("by_task", "Success rate and planning steps per configuration (Table I)", columns, rows, notes)


def _cell_of(key: str) -> Callable[[dict[str, Any]], str]:
    return lambda row: _cell(row, key)


def _cell(row: dict[str, Any], key: str) -> str:
    cell = row.get(key)
    if not cell or not cell["n"]:
        return "–"
    return f"{cell['successes']} / {cell['n']}"


ROW_LABELS = {"model": "Model", "perception": "Perception module", "prompt": "Prompt", "task": "Experiment",
              "variant": "Variant"}


def matrix_table(
    queries: ReportQueries,
    name: str,
    title: str,
    lead: str,
    column: str,
    with_cost: bool = True,
    extra: Callable[[GroupCounts], dict[str, Any]] | None = None,
    extra_columns: Sequence[Column] = (),
) -> Table:
    """Successes / n per (configuration without ``column``, value of ``column``), and totals per row.

    The row is the rest of the configuration, ``lead`` dimension first, so no row pools two models,
    prompts, perception modules or variants; each scenario counts once per cell and per row."""
    # A variant belongs to its task: with tasks as columns, the variant goes with the column.
    folded = {column} | ({"variant"} if column == "task" else set())
    others = [d for d in ("task", "model", "prompt", "perception", "variant") if d not in folded]
    order = [lead] + [d for d in others if d != lead]
    counts = queries.configurations(row=tuple(DIMENSION_COLUMNS[d] for d in order), taxonomy=extra is not None)
    position = {d: CONFIGURATION.index(DIMENSION_COLUMNS[d]) for d in DIMENSION_COLUMNS}

    variants_of: dict[str, set[str]] = defaultdict(set)
    for key in counts.groups:
        variants_of[key[position["task"]]].add(key[position["variant"]])

    def col_value(key: tuple[str, ...]) -> str:
        task = key[position["task"]]
        if column == "task" and len(variants_of[task]) > 1:  # one variant only: the task names the column
            return f"{task} {key[position['variant']]}"
        return key[position[column]]

    by_row: dict[tuple, dict[str, GroupCounts]] = defaultdict(dict)
    for key, group in counts.groups.items():
        cells = by_row[tuple(key[position[d]] for d in order)]
        cells.setdefault(col_value(key), GroupCounts()).add(group)
    cols = sorted({col for cells in by_row.values() for col in cells})
    rows = []
    for key, cells in sorted(by_row.items()):
        row: dict[str, Any] = {"row": key[0], **dict(zip(order, key))}
        members = GroupCounts.merged(cells.values())
        members.wall_median_s = counts.row_medians.get(key)
        for col in cols:
            stats = group_stats(cells.get(col, GroupCounts()))
            row[col] = {k: stats[k] for k in ("n", "successes", "success_rate", "ci_low", "ci_high")}
        row.update(group_stats(members))
        if extra is not None:
            row.update(extra(members))
        rows.append(row)
    shown = [d for d in order if d == lead or len({r[d] for r in rows}) > 1]  # constant dimensions go to a note
    columns = [Column(d, ROW_LABELS[d], align="left") for d in shown]
    columns += [Column(col, col, _cell_of(col)) for col in cols]
    columns.append(Column("success_rate", "All", _rate))
    columns.append(Column("ci_low", "95 % Wilson CI", _interval))
    columns.append(Column("excluded", "Excluded", _excluded))
    columns += list(extra_columns)
    if with_cost:
        columns += COST_COLUMNS
    notes = ["Cells are successes / n; a row is one configuration (all but the column dimension)."]
    constant = [d for d in order if d not in shown and rows]
    if constant:
        notes.append("Same in every row: " + ", ".join(f"{ROW_LABELS[d].lower()} {rows[0][d]}" for d in constant) + ".")
    notes += _repeats_note(counts)
    if "prompt" in shown:
        notes += _prompt_legend(counts)
    return Table(name, title, columns, rows, notes)


def table_by_variant(queries: ReportQueries) -> Table:
    """The paper's Table II: needle variant x perception module."""
    with_variant = queries.with_variants_only()
    table = matrix_table(
        with_variant, "by_variant", "Successes per needle variant and perception module (Table II)",
        "perception", "variant", with_cost=False,
    )
    without = queries.trial_count() - with_variant.trial_count()
    if without:
        table.notes.append(f"{without} trial(s) of tasks without variants are not shown.")
    return table


def llm_comparison(members: GroupCounts) -> dict[str, Any]:
    """The paper's comparison of LLMs: errors per trial, error-limit endings, the error taxonomy."""
    return {
        "errors": members.errors,
        "errors_per_trial": members.errors / members.n if members.n else None,
        "error_limit_trials": members.error_limit,
        "taxonomy": {key: members.taxonomy[key] for key in CATEGORY_LABELS},
        "verify_mismatches": members.taxonomy["verify_mismatch"],
        "replans": members.taxonomy["replan"],
    }


def _taxonomy_cell(key: str) -> Callable[[dict[str, Any]], str]:
    return lambda row: str(row["taxonomy"][key])


def table_by_model(queries: ReportQueries) -> Table:
    extra_columns = [
        Column("errors_per_trial", "Errors / trial", lambda r: "–" if r["errors_per_trial"] is None else f"{r['errors_per_trial']:.2f}"),
        Column("error_limit_trials", "Error limit"),
        *(Column(f"taxonomy.{key}", label, _taxonomy_cell(key)) for key, label in CATEGORY_LABELS.items()),
        Column("verify_mismatches", "Verify mismatch"),
        Column("replans", "Replans"),
    ]
    table = matrix_table(queries, "by_model", "Model comparison (models x tasks)", "model", "task",
                         extra=llm_comparison, extra_columns=extra_columns)
    table.notes.append("Errors are classified by the error taxonomy rule below (from the recorded error events).")
    return table


def table_by_perception(queries: ReportQueries) -> Table:
    return matrix_table(queries, "by_perception", "Perception modules x tasks", "perception", "task")


def table_by_prompt(queries: ReportQueries) -> Table:
    return matrix_table(queries, "by_prompt", "Prompts x tasks", "prompt", "task")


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


TABLE_BUILDERS: dict[str, Callable[[ReportQueries], Table]] = {
    "task": table_by_task,
    "model": table_by_model,
    "variant": table_by_variant,
    "perception": table_by_perception,
    "prompt": table_by_prompt,
}
