"""Assemble a report: filter trials, classify them (rule + latest annotation), build the tables."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sufia.errors import UnknownName
from sufia.reports.annotations import Annotation, AnnotationLog
from sufia.reports.compare import Side, comparison_table, flips_table
from sufia.reports.failure import ClassifiedTrial, classify, rule_text
from sufia.reports.tables import TABLE_BUILDERS, Table, model_label
from sufia.reports.taxonomy import rule_text as taxonomy_rule_text
from sufia.store.summary import TrialSummary

REPORT_FORMAT = "sufia-report"
REPORT_VERSION = 1  # of the JSON document; bump when a field changes meaning
FILTER_KEYS = ("task", "model", "outcome", "variant", "perception")


@dataclass
class Report:
    by: str
    filters: dict[str, Any]
    trials: list[ClassifiedTrial]
    tables: list[Table]
    rule: str = field(default_factory=rule_text)
    compare: tuple[str, str] | None = None
    ledger: dict[str, Any] | None = None
    """The store ledger's head when the report was made (head, entries, signature), to anchor the report."""

    def ledger_line(self) -> str | None:
        if not self.ledger:
            return None
        ledger = self.ledger
        broken = "" if ledger["ok"] else "; BROKEN"
        return f"Store ledger head {ledger['head']} ({ledger['entries']} entries, {ledger['signature']}{broken})"

    def as_json(self) -> dict[str, Any]:
        return {
            "format": REPORT_FORMAT,
            "version": REPORT_VERSION,
            "by": self.by,
            "filters": self.filters,
            "compare": list(self.compare) if self.compare else None,
            "tables": [t.as_json() for t in self.tables],
            "trials": [
                {
                    "id": t.summary.id, "task": t.summary.task, "model": model_label(t.summary),
                    "scripted": t.summary.scripted, "seed": t.summary.seed, "variant": t.summary.variant,
                    "perception": t.summary.perception, "outcome": t.summary.outcome,
                    "classification": t.final, "automatic_classification": t.automatic, "rule": t.rule,
                    "annotation": t.annotation,
                }
                for t in self.trials
            ],
            "classification_rule": self.rule,
            "ledger": self.ledger,
            "error_taxonomy_rule": taxonomy_rule_text(),
        }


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
    return Report(by, dict(filters or {}), trials, tables, compare=compare)


def store_ledger_head(store) -> dict[str, Any]:
    from sufia.store.verification import ledger_status

    status = ledger_status(store, store.ledger.read())
    return {k: status[k] for k in ("head", "entries", "signature", "ok")}


def report_from_store(store, by: str = "task", compare: tuple[str, str] | None = None,
                      include_exact_replays: bool = False, **filters: Any) -> Report:
    """Report over ``store.trials(**filters)`` with the store's annotations applied.

    Exact replays (model 'recorded') are checks that a recording reproduces, not new trials of a
    model: they are left out unless asked for, so they never count twice in a success rate."""
    used = {k: v for k, v in filters.items() if k in FILTER_KEYS and v is not None}
    ignored = None
    if compare is not None and "model" in used:
        # Both sides of a pair must survive the filter; a model filter would remove one of them.
        ignored = used.pop("model")
    summaries = store.trials(**used)
    if not include_exact_replays:
        summaries = [s for s in summaries if s.provider != "recorded"]
    annotations = AnnotationLog(store.path).latest_by_trial()
    taxonomy = None
    if by == "model" and compare is None:
        from sufia.reports.taxonomy import trial_taxonomy

        taxonomy = trial_taxonomy(store.index)
    report = build_report(summaries, annotations, by=by, compare=compare, filters=used, taxonomy=taxonomy)
    report.ledger = store_ledger_head(store)
    if ignored is not None:
        report.tables[0].notes.append(f"--model {ignored} was ignored: the sides of --compare choose the models.")
    return report
