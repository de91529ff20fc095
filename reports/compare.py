"""Paired comparison of replays against their originals (``sufia report --compare A B``).

A side is ``model:NAME``, ``prompt:SHA256-PREFIX`` or ``perception:NAME``; a bare value means a
model. Trials are paired through ``parent_id``: an original and its replays form one scenario
group (a replay of a replay joins its root's group), and within a group the earliest trial that
matches A is paired with the earliest that matches B. Same scenario, so the exact McNemar test
applies: under H0 the discordant pairs split 50/50 and the p-value is a two-sided binomial test
on them.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

from sufia.errors import UsageError
from sufia.reports.configuration import scenario_of as _root
from sufia.reports.failure import ClassifiedTrial
from sufia.reports.stats import mcnemar_exact, wilson_interval
from sufia.reports.tables import SCRIPTED_LABEL, Column, Table
from sufia.store.summary import TrialSummary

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
        groups[_root(trial.summary, by_id)].append(trial)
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
