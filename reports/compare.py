"""Paired comparison of replays against their originals (``sufia report --compare A B``).

A side is ``model:NAME``, ``prompt:SHA256-PREFIX`` or ``perception:NAME``; a bare value means a
model. Trials are paired through ``parent_id``: an original and its replays form one scenario
group (a replay of a replay joins its root's group), and within a group the earliest trial that
matches A is paired with the earliest that matches B. Same scenario, so the exact McNemar test
applies: under H0 the discordant pairs split 50/50 and the p-value is a two-sided binomial test
on them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import func
from sqlalchemy.sql.elements import ColumnElement

from sufia.errors import UsageError
from sufia.reports.queries import PairCounts, ReportQueries
from sufia.reports.stats import mcnemar_exact, wilson_interval
from sufia.reports.tables import SCRIPTED_LABEL, Column, Table

SIDE_KINDS = ("model", "prompt", "perception")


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

    def condition(self, trial: Any) -> ColumnElement:
        """SQL: does a trial (its index columns) belong to this side."""
        if self.kind == "model":
            return trial.model == self.value
        if self.kind == "prompt":  # a prefix, compared exactly (LIKE would ignore case on SQLite)
            return func.substr(trial.prompt_sha256, 1, len(self.value)) == self.value
        return trial.perception == self.value

    def __str__(self) -> str:
        return f"{self.kind}:{self.value}"


def pair_notes(found: PairCounts) -> list[str]:
    """What was left out of the pairs, and why."""
    notes = []
    unpaired = found.only_a + found.only_b
    if unpaired:
        notes.append(f"{unpaired} scenario(s) have only one side and are not paired "
                     f"(only A: {found.only_a}, only B: {found.only_b}).")
    if found.excluded_causes:
        causes = ", ".join(f"{cause} {n}" for cause, n in sorted(found.excluded_causes.items()))
        notes.append(f"excluded: {sum(found.excluded_causes.values())} ({causes}): pair(s) dropped because one side is not counted "
                     "(an infrastructure error, interrupted, or excluded by a reviewer).")
    if found.mismatched:
        notes.append(f"{found.mismatched} pair(s) dropped because task, seed or variant differ.")
    return notes


def comparison_stats(both: int, neither: int, a_only: int, b_only: int) -> dict[str, Any]:
    n = both + neither + a_only + b_only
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


def _stats(counts: dict[str, int]) -> dict[str, Any]:
    return comparison_stats(counts["both_success"], counts["both_failure"], counts["a_success_b_failure"],
                            counts["a_failure_b_success"])


PAIR_FIELDS = ("a_id", "b_id", "task", "seed", "variant", "a_success", "b_success")


def comparison_table(found: PairCounts, a: Side, b: Side) -> Table:
    rows = [{"task": task, **_stats(counts)} for task, counts in sorted(found.by_task.items())]
    total = {k: sum(counts[k] for counts in found.by_task.values())
             for k in ("both_success", "both_failure", "a_success_b_failure", "a_failure_b_success")}
    rows.append({"task": "all", **_stats(total)})
    rows[-1]["flips"] = [{k: flip[k] for k in PAIR_FIELDS} for flip in found.flips]
    rows[-1]["unpaired"] = {"only_a": found.only_a, "only_b": found.only_b, "excluded": sum(found.excluded_causes.values()),
                            "excluded_causes": dict(sorted(found.excluded_causes.items())), "mismatched": found.mismatched}

    def rate(key: str, count: str):
        return lambda r: "–" if not r["pairs"] else f"{100 * r[key]:.0f} % ({r[count]}/{r['pairs']})"

    def side_label(name: str, side: Side, scripted: bool) -> str:
        return f"{name} {side}" + (f" ({SCRIPTED_LABEL})" if scripted else "")

    a_label = side_label("A", a, found.a_scripted)
    b_label = side_label("B", b, found.b_scripted)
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
    notes = [f"{a_label}, {b_label}; pairs share a scenario through parent_id (original and its replays).", *pair_notes(found)]
    return Table("compare", f"Paired comparison: {a} vs {b}", columns, rows, notes)


def flips_table(found: PairCounts, a: Side, b: Side) -> Table:
    """Every scenario whose result differs between A and B, with both trial ids."""
    rows = [
        {**{k: flip[k] for k in PAIR_FIELDS}, "direction": "A ✓ → B ✗" if flip["a_success"] else "A ✗ → B ✓",
         "a_classification": flip["a_classification"], "b_classification": flip["b_classification"]}
        for flip in found.flips
    ]
    pairs = sum(sum(counts.values()) for counts in found.by_task.values())
    columns = [Column(k, label, align="left") for k, label in (
        ("direction", "Flip"), ("task", "Task"), ("seed", "Seed"), ("variant", "Variant"), ("a_id", f"A trial ({a})"),
        ("a_classification", "A result"), ("b_id", f"B trial ({b})"), ("b_classification", "B result"))]
    return Table("flips", f"Flipped scenarios: {a} vs {b}", columns, rows,
                 [f"{len(rows)} of {pairs} paired scenario(s) flipped."])


def comparison_tables(queries: ReportQueries, a: Side, b: Side) -> list[Table]:
    """The paired comparison and its flips, from one pairing in the index's database."""
    both = queries.trial_matching_both(a.condition, b.condition)
    if both is not None:
        raise UsageError(f"trial {both} matches both sides {a} and {b}; name sides that differ")
    found = queries.pairs(a.condition, b.condition)
    return [comparison_table(found, a, b), flips_table(found, a, b)]
