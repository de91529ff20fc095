"""The report's former Python aggregation, kept as the reference the SQL path (sufia/reports/queries.py)
must equal: trials classified one by one, grouped in dicts, once per scenario by walking parent_id.
Table assembly and rendering reuse the production Column, Table and cell renderers (presentation,
not counting). Used by tests/test_report_sql.py only."""

from __future__ import annotations

import hashlib
import json
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from sqlalchemy import select

from sufia.errors import UnknownName, UsageError
from sufia.reports.annotations import Annotation
from sufia.reports.compare import SIDE_KINDS
from sufia.reports.configuration import DIMENSIONS, model_label
from sufia.reports.failure import ERROR_LIMIT, ClassifiedTrial, classify
from sufia.reports.report import Report
from sufia.reports.stats import mcnemar_exact, median_or_none, wilson_interval
from sufia.reports.tables import (
    CONFIG_COLUMNS,
    COST_COLUMNS,
    ROW_LABELS,
    SCRIPTED_LABEL,
    Column,
    Table,
    _cell_of,
    _excluded,
    _interval,
    _rate,
    _steps,
    _taxonomy_cell,
)
from sufia.reports.taxonomy import CATEGORY_LABELS, COUNTED_EVENTS, categorize
from sufia.store.summary import TrialSummary


# ---- configuration.py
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

# ---- taxonomy.py
def trial_taxonomy(index) -> dict[str, Counter]:  # the former taxonomy.trial_taxonomy
    """trial id -> counts of each error category, 'verify_mismatch', 'replan' and 'error_limit'."""
    from sufia.store.index import EventRow

    table = EventRow.__table__
    statement = select(table.c.trial_id, table.c.event, table.c.message, table.c.detail).where(
        table.c.event.in_(COUNTED_EVENTS))
    counts: dict[str, Counter] = defaultdict(Counter)
    with index.engine.connect() as conn:
        for trial_id, event, message, detail in conn.execute(statement):
            if event == "error":
                counts[trial_id][categorize(message or "", json.loads(detail or "{}"))] += 1
            else:
                counts[trial_id][event] += 1
    return counts



# ---- tables.py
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
        "excluded_causes": dict(sorted(Counter(t.excluded_because for t in trials if not t.counted).items())),
        "llm_calls": llm_calls,
        "tokens": sum(t.summary.prompt_tokens + t.summary.completion_tokens for t in counted),
        "llm_latency_per_call_s": latency / llm_calls if llm_calls else None,
        "wall_time_median_s": median_or_none([t.summary.wall_time_s for t in counted]),
        "reviewed": sum(1 for t in trials if t.annotation is not None),
    }


@dataclass
class Grouping:
    """Trials grouped by configuration key, each scenario once per group (configuration.py)."""

    groups: dict[tuple, list[ClassifiedTrial]]
    repeats_dropped: int

    @classmethod
    def of(cls, trials: list[ClassifiedTrial], key: Callable[[Configuration], tuple]) -> Grouping:
        by_id = {t.summary.id: t.summary for t in trials}
        raw: dict[tuple, list[ClassifiedTrial]] = defaultdict(list)
        for trial in trials:
            raw[key(Configuration.of(trial.summary))].append(trial)
        groups, dropped = {}, 0
        for group_key, members in raw.items():
            groups[group_key], repeats = once_per_scenario(members, by_id)
            dropped += repeats
        return cls(groups, dropped)

    def notes(self) -> list[str]:
        if not self.repeats_dropped:
            return []
        return [f"{self.repeats_dropped} repeated trial(s) of a scenario already counted in the same row are left out "
                "(a scenario counts once per row: its earliest trial)."]


def _prompt_legend(trials: list[ClassifiedTrial]) -> list[str]:
    legend = prompt_instructions(trials)
    return [f"Prompt {label}: template sha256 {v['template_sha256'][:12]}…, instruction {v['instruction']!r}"
            for label, v in sorted(legend.items())]


def table_by_task(trials: list[ClassifiedTrial], taxonomy: dict | None = None) -> Table:
    """The paper's Table I: one row per configuration (task x model x prompt x perception x variant)."""
    grouping = Grouping.of(trials, lambda c: (c.task, c.model, c.prompt, c.perception, c.variant))
    rows = [{"task": k[0], "model": k[1], "prompt": k[2], "perception": k[3], "variant": k[4], **group_stats(members)}
            for k, members in sorted(grouping.groups.items())]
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
        *grouping.notes(),
        *_prompt_legend(trials),
    ]
    if constant:
        notes.insert(1, "Same in every row: " + ", ".join(f"{d} {rows[0][d]}" for d in constant) + ".")
    return Table("by_task", "Success rate and planning steps per configuration (Table I)", columns, rows, notes)


def matrix_table(
    trials: list[ClassifiedTrial],
    name: str,
    title: str,
    lead: str,
    column: str,
    with_cost: bool = True,
    extra: Callable[[list[ClassifiedTrial]], dict[str, Any]] | None = None,
    extra_columns: Sequence[Column] = (),
) -> Table:
    """Successes / n per (configuration without ``column``, value of ``column``), and totals per row.

    The row is the rest of the configuration, ``lead`` dimension first, so no row pools two models,
    prompts, perception modules or variants; each scenario counts once per cell and per row."""
    # A variant belongs to its task: with tasks as columns, the variant goes with the column.
    folded = {column} | ({"variant"} if column == "task" else set())
    others = [d for d in ("task", "model", "prompt", "perception", "variant") if d not in folded]
    order = [lead] + [d for d in others if d != lead]

    def row_key(c: Configuration) -> tuple:
        return tuple(getattr(c, d) for d in order)

    variants_of: dict[str, set[str]] = defaultdict(set)
    for trial in trials:
        variants_of[trial.summary.task].add(trial.summary.variant or "–")

    def col_value(c: Configuration) -> str:
        if column == "task" and len(variants_of[c.task]) > 1:  # one variant only: the task names the column
            return f"{c.task} {c.variant}"
        return getattr(c, column)

    grouping = Grouping.of(trials, lambda c: (*row_key(c), col_value(c)))
    by_row: dict[tuple, dict[str, list[ClassifiedTrial]]] = defaultdict(dict)
    for key, members in grouping.groups.items():
        by_row[key[:-1]][key[-1]] = members
    cols = sorted({key[-1] for key in grouping.groups})
    rows = []
    for key, cells in sorted(by_row.items()):
        row: dict[str, Any] = {"row": key[0], **dict(zip(order, key))}
        members = [t for cell in cells.values() for t in cell]
        for col in cols:
            stats = group_stats(cells.get(col, []))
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
    notes += grouping.notes()
    if "prompt" in shown:
        notes += _prompt_legend(trials)
    return Table(name, title, columns, rows, notes)


def table_by_variant(trials: list[ClassifiedTrial], taxonomy: dict | None = None) -> Table:
    """The paper's Table II: needle variant x perception module."""
    with_variant = [t for t in trials if t.summary.variant is not None]
    table = matrix_table(
        with_variant, "by_variant", "Successes per needle variant and perception module (Table II)",
        "perception", "variant", with_cost=False,
    )
    if len(with_variant) < len(trials):
        table.notes.append(f"{len(trials) - len(with_variant)} trial(s) of tasks without variants are not shown.")
    return table


def llm_comparison(taxonomy: dict[str, Counter]) -> Callable[[list[ClassifiedTrial]], dict[str, Any]]:
    """The paper's comparison of LLMs: errors per trial, error-limit endings, the error taxonomy."""

    def stats(members: list[ClassifiedTrial]) -> dict[str, Any]:
        counted = [t for t in members if t.counted]
        totals: Counter = Counter()
        for t in counted:
            totals.update(taxonomy.get(t.summary.id, Counter()))
        errors = sum(t.summary.errors for t in counted)
        limit = sum(1 for t in counted if t.summary.errors >= ERROR_LIMIT or "error limit of" in t.summary.reason)
        return {
            "errors": errors,
            "errors_per_trial": errors / len(counted) if counted else None,
            "error_limit_trials": limit,
            "taxonomy": {key: totals[key] for key in CATEGORY_LABELS},
            "verify_mismatches": totals["verify_mismatch"],
            "replans": totals["replan"],
        }

    return stats


def table_by_model(trials: list[ClassifiedTrial], taxonomy: dict | None = None) -> Table:
    taxonomy = taxonomy or {}
    extra_columns = [
        Column("errors_per_trial", "Errors / trial", lambda r: "–" if r["errors_per_trial"] is None else f"{r['errors_per_trial']:.2f}"),
        Column("error_limit_trials", "Error limit"),
        *(Column(f"taxonomy.{key}", label, _taxonomy_cell(key)) for key, label in CATEGORY_LABELS.items()),
        Column("verify_mismatches", "Verify mismatch"),
        Column("replans", "Replans"),
    ]
    table = matrix_table(trials, "by_model", "Model comparison (models x tasks)", "model", "task",
                         extra=llm_comparison(taxonomy), extra_columns=extra_columns)
    table.notes.append("Errors are classified by the error taxonomy rule below (from the recorded error events).")
    return table


def table_by_perception(trials: list[ClassifiedTrial], taxonomy: dict | None = None) -> Table:
    return matrix_table(trials, "by_perception", "Perception modules x tasks", "perception", "task")


def table_by_prompt(trials: list[ClassifiedTrial], taxonomy: dict | None = None) -> Table:
    return matrix_table(trials, "by_prompt", "Prompts x tasks", "prompt", "task")


TABLE_BUILDERS: dict[str, Callable[..., Table]] = {
    "task": table_by_task,
    "model": table_by_model,
    "variant": table_by_variant,
    "perception": table_by_perception,
    "prompt": table_by_prompt,
}


# ---- compare.py
@dataclass(frozen=True)
class Side:
    kind: str
    value: str

    @classmethod
    def parse(cls, text: str) -> Side:
        kind, sep, value = text.partition(":")
        if not sep:
            return cls("model", text)
        if kind not in SIDE_KINDS or not value:
            raise UsageError(f"bad comparison side {text!r}; use model:NAME, prompt:SHA256-PREFIX or perception:NAME")
        return cls(kind, value)

    def matches(self, trial: TrialSummary) -> bool:
        if self.kind == "model":
            return trial.model == self.value
        if self.kind == "prompt":
            return trial.prompt_sha256.startswith(self.value)
        return trial.perception == self.value

    def __str__(self) -> str:
        return f"{self.kind}:{self.value}"


@dataclass(frozen=True)
class Pair:
    a: ClassifiedTrial
    b: ClassifiedTrial

    def as_json(self) -> dict[str, Any]:
        return {
            "a_id": self.a.summary.id, "b_id": self.b.summary.id, "task": self.a.summary.task,
            "seed": self.a.summary.seed, "variant": self.a.summary.variant,
            "a_success": self.a.success, "b_success": self.b.success,
        }


def find_pairs(trials: list[ClassifiedTrial], a: Side, b: Side) -> tuple[list[Pair], list[str], dict[str, Any]]:
    """Pairs of (A, B) on the same scenario, notes on what was left out and why, and those counts."""
    by_id = {t.summary.id: t.summary for t in trials}
    groups: dict[str, list[ClassifiedTrial]] = defaultdict(list)
    for trial in trials:
        if a.matches(trial.summary) and b.matches(trial.summary):
            raise UsageError(f"trial {trial.summary.id} matches both sides {a} and {b}; name sides that differ")
        groups[scenario_of(trial.summary, by_id)].append(trial)
    pairs, notes = [], []
    unpaired = mismatched = 0
    excluded: dict[str, int] = defaultdict(int)
    only = {"A": 0, "B": 0}
    for root in sorted(groups):
        members = sorted(groups[root], key=lambda t: (t.summary.started_at, t.summary.id))
        side_a = [t for t in members if a.matches(t.summary)]
        side_b = [t for t in members if b.matches(t.summary)]
        if not side_a or not side_b:
            if side_a or side_b:
                unpaired += 1
                only["A" if side_a else "B"] += 1
            continue
        first_a, first_b = side_a[0], side_b[0]
        if (first_a.summary.task, first_a.summary.seed, first_a.summary.variant) != (
            first_b.summary.task, first_b.summary.seed, first_b.summary.variant
        ):
            mismatched += 1
            continue
        if not (first_a.counted and first_b.counted):
            for side in (first_a, first_b):
                if not side.counted:
                    excluded[side.excluded_because or "excluded"] += 1
                    break
            continue
        pairs.append(Pair(first_a, first_b))
    if unpaired:
        notes.append(f"{unpaired} scenario(s) have only one side and are not paired "
                     f"(only A: {only['A']}, only B: {only['B']}).")
    if excluded:
        causes = ", ".join(f"{cause} {n}" for cause, n in sorted(excluded.items()))
        notes.append(f"excluded: {sum(excluded.values())} ({causes}): pair(s) dropped because one side is not counted "
                     "(an infrastructure error, interrupted, or excluded by a reviewer).")
    if mismatched:
        notes.append(f"{mismatched} pair(s) dropped because task, seed or variant differ.")
    counts = {"only_a": only["A"], "only_b": only["B"], "excluded": sum(excluded.values()),
              "excluded_causes": dict(sorted(excluded.items())), "mismatched": mismatched}
    return pairs, notes, counts


def comparison_stats(pairs: list[Pair]) -> dict[str, Any]:
    both = sum(1 for p in pairs if p.a.success and p.b.success)
    neither = sum(1 for p in pairs if not p.a.success and not p.b.success)
    a_only = sum(1 for p in pairs if p.a.success and not p.b.success)
    b_only = sum(1 for p in pairs if p.b.success and not p.a.success)
    n = len(pairs)
    a_succ, b_succ = both + a_only, both + b_only
    a_low, a_high = wilson_interval(a_succ, n)
    b_low, b_high = wilson_interval(b_succ, n)
    return {
        "pairs": n, "both_success": both, "both_failure": neither,
        "a_success_b_failure": a_only, "a_failure_b_success": b_only,
        "a_successes": a_succ, "b_successes": b_succ,
        "a_rate": a_succ / n if n else None, "b_rate": b_succ / n if n else None,
        "a_ci": [a_low, a_high], "b_ci": [b_low, b_high],
        "mcnemar_exact_p": mcnemar_exact(a_only, b_only),
    }


def comparison_table(trials: list[ClassifiedTrial], a: Side, b: Side) -> Table:
    pairs, notes, counts = find_pairs(trials, a, b)
    by_task: dict[str, list[Pair]] = defaultdict(list)
    for pair in pairs:
        by_task[pair.a.summary.task].append(pair)
    rows = [{"task": task, **comparison_stats(members)} for task, members in sorted(by_task.items())]
    rows.append({"task": "all", **comparison_stats(pairs)})
    for row in rows:
        if row["task"] == "all":
            row["flips"] = [p.as_json() for p in pairs if p.a.success != p.b.success]
            row["unpaired"] = counts

    def rate(key: str, count: str):
        return lambda r: "–" if not r["pairs"] else f"{100 * r[key]:.0f} % ({r[count]}/{r['pairs']})"

    def side_label(name: str, side: Side, trials_of_side: list[ClassifiedTrial]) -> str:
        scripted = bool(trials_of_side) and all(t.summary.scripted for t in trials_of_side)
        return f"{name} {side}" + (f" ({SCRIPTED_LABEL})" if scripted else "")

    a_label = side_label("A", a, [p.a for p in pairs])
    b_label = side_label("B", b, [p.b for p in pairs])
    columns = [
        Column("task", "Task", align="left"),
        Column("pairs", "Pairs"),
        Column("a_rate", a_label, rate("a_rate", "a_successes")),
        Column("b_rate", b_label, rate("b_rate", "b_successes")),
        Column("both_success", "Both ✓"),
        Column("both_failure", "Both ✗"),
        Column("a_success_b_failure", "A ✓ → B ✗"),
        Column("a_failure_b_success", "A ✗ → B ✓"),
        Column("mcnemar_exact_p", "McNemar exact p", lambda r: f"{r['mcnemar_exact_p']:.4g}"),
    ]
    notes = [f"{a_label}, {b_label}; pairs share a scenario through parent_id (original and its replays).", *notes]
    return Table("compare", f"Paired comparison: {a} vs {b}", columns, rows, notes)


def flips_table(trials: list[ClassifiedTrial], a: Side, b: Side) -> Table:
    """Every scenario whose result differs between A and B, with both trial ids."""
    pairs, _, _ = find_pairs(trials, a, b)
    rows = [
        {**p.as_json(), "direction": "A ✓ → B ✗" if p.a.success else "A ✗ → B ✓",
         "a_classification": p.a.final, "b_classification": p.b.final}
        for p in pairs if p.a.success != p.b.success
    ]
    columns = [Column(k, label, align="left") for k, label in (
        ("direction", "Flip"), ("task", "Task"), ("seed", "Seed"), ("variant", "Variant"), ("a_id", f"A trial ({a})"),
        ("a_classification", "A result"), ("b_id", f"B trial ({b})"), ("b_classification", "B result"))]
    return Table("flips", f"Flipped scenarios: {a} vs {b}", columns, rows,
                 [f"{len(rows)} of {len(pairs)} paired scenario(s) flipped."])

# ---- report.py
def classify_all(summaries: list[TrialSummary], annotations: dict[str, Annotation]) -> list[ClassifiedTrial]:
    classified = []
    for summary in summaries:
        latest = annotations.get(summary.id)
        classified.append(classify(summary, latest.model_dump() if latest else None))
    return classified


def build_report(
    summaries: list[TrialSummary],
    annotations: dict[str, Annotation],
    by: str = "task",
    compare: tuple[str, str] | None = None,
    filters: dict[str, Any] | None = None,
    taxonomy: dict | None = None,
) -> Report:
    """``taxonomy``: trial id -> error-category counts (reports/taxonomy.py), for ``by="model"``."""
    if by not in TABLE_BUILDERS:
        raise UnknownName("report grouping", by, sorted(TABLE_BUILDERS))
    trials = classify_all(sorted(summaries, key=lambda s: (s.started_at, s.id)), annotations)
    if compare is not None:
        a, b = Side.parse(compare[0]), Side.parse(compare[1])
        tables = [comparison_table(trials, a, b), flips_table(trials, a, b)]
    else:
        tables = [TABLE_BUILDERS[by](trials, taxonomy)]
    if not trials:
        tables[0].notes.insert(0, "No trials match the filters" + (f" {filters}." if filters else "."))
    entries = [
        {
            "id": t.summary.id, "task": t.summary.task, "model": model_label(t.summary),
            "scripted": t.summary.scripted, "seed": t.summary.seed, "variant": t.summary.variant,
            "perception": t.summary.perception, "outcome": t.summary.outcome,
            "classification": t.final, "automatic_classification": t.automatic, "rule": t.rule,
            "annotation": t.annotation,
        }
        for t in trials
    ]
    return Report(by, dict(filters or {}), tables, len(trials), load_trials=lambda: trials, load_trial_entries=lambda: entries,
                  compare=compare)


FILTER_KEYS = ("task", "model", "outcome", "variant", "perception")


def reference_report_from_store(store, by: str = "task", compare: tuple[str, str] | None = None,
                                include_exact_replays: bool = False, **filters: Any) -> Report:
    """The former report_from_store: every matching TrialSummary through the Python path above."""
    from sufia.reports.annotations import AnnotationLog
    from sufia.reports.report import store_ledger_head

    used = {k: v for k, v in filters.items() if k in FILTER_KEYS and v is not None}
    ignored = None
    if compare is not None and "model" in used:
        ignored = used.pop("model")
    summaries = store.trials(**used)
    if not include_exact_replays:
        summaries = [s for s in summaries if s.provider != "recorded"]
    annotations = AnnotationLog(store.path).latest_by_trial()
    taxonomy = trial_taxonomy(store.index) if by == "model" and compare is None else None
    report = build_report(summaries, annotations, by=by, compare=compare, filters=used, taxonomy=taxonomy)
    report.ledger = store_ledger_head(store)
    if ignored is not None:
        report.tables[0].notes.append(f"--model {ignored} was ignored: the sides of --compare choose the models.")
    return report


