"""Assemble a report: filter trials, classify them (rule + latest annotation), build the tables."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from sufia.errors import UnknownName
from sufia.reports.annotations import Annotation, AnnotationLog
from sufia.reports.compare import Side, comparison_tables
from sufia.reports.failure import ClassifiedTrial, rule_text
from sufia.reports.queries import ReportQueries, Selection
from sufia.reports.tables import TABLE_BUILDERS, Table
from sufia.reports.taxonomy import rule_text as taxonomy_rule_text
from sufia.store.summary import TrialSummary

REPORT_FORMAT = "sufia-report"
REPORT_VERSION = 1  # of the JSON document; bump when a field changes meaning
FILTER_KEYS = ("task", "model", "outcome", "variant", "perception")


@dataclass
class Report:
    by: str
    filters: dict[str, Any]
    tables: list[Table]
    n_trials: int
    """How many trials the report covers (the tables count each scenario once per row)."""
    load_trials: Callable[[], list[ClassifiedTrial]] = field(default=list, repr=False)
    load_trial_entries: Callable[[], list[dict[str, Any]]] = field(default=list, repr=False)
    rule: str = field(default_factory=rule_text)
    compare: tuple[str, str] | None = None
    ledger: dict[str, Any] | None = None
    """The store ledger's head when the report was made (head, entries, signature), to anchor the report."""

    @cached_property
    def trials(self) -> list[ClassifiedTrial]:
        """Every covered trial, classified, oldest first: read when a format lists them (html), not for the tables."""
        return self.load_trials()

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
            "trials": self.load_trial_entries(),
            "classification_rule": self.rule,
            "ledger": self.ledger,
            "error_taxonomy_rule": taxonomy_rule_text(),
        }


def report_from_index(
    index,
    annotations: dict[str, Annotation],
    by: str = "task",
    compare: tuple[str, str] | None = None,
    filters: dict[str, Any] | None = None,
    include_exact_replays: bool = False,
) -> Report:
    """The report over the index's trials that match ``filters`` (index columns), counted in its database,
    with the latest reviewer annotation of each trial applied."""
    if by not in TABLE_BUILDERS:
        raise UnknownName("report grouping", by, sorted(TABLE_BUILDERS))
    verdicts = {trial_id: annotation.verdict for trial_id, annotation in annotations.items()}
    queries = ReportQueries(index, Selection(dict(filters or {}), include_exact_replays, verdicts))
    if compare is not None:
        tables = comparison_tables(queries, Side.parse(compare[0]), Side.parse(compare[1]))
    else:
        tables = [TABLE_BUILDERS[by](queries)]
    n_trials = queries.trial_count()
    if not n_trials:
        tables[0].notes.insert(0, "No trials match the filters" + (f" {filters}." if filters else "."))
    return Report(by, dict(filters or {}), tables, n_trials, load_trials=lambda: queries.trials(annotations),
                  load_trial_entries=lambda: queries.trial_entries(annotations), compare=compare)


def build_report(
    summaries: list[TrialSummary],
    annotations: dict[str, Annotation],
    by: str = "task",
    compare: tuple[str, str] | None = None,
    filters: dict[str, Any] | None = None,
) -> Report:
    """The report over the given trials (every one counted: ``filters`` only names them in the notes),
    put into an in-memory index and counted by the same SQL as a store's report."""
    from sufia.store.index import Index

    if by not in TABLE_BUILDERS:
        raise UnknownName("report grouping", by, sorted(TABLE_BUILDERS))
    index = Index.new_in_memory()
    index.put_trials((summary, {}) for summary in summaries)
    report = report_from_index(index, annotations, by=by, compare=compare, include_exact_replays=True)
    report.filters = dict(filters or {})
    if not report.n_trials and filters:
        report.tables[0].notes[0] = f"No trials match the filters {filters}."
    return report


def store_ledger_head(store) -> dict[str, Any]:
    from sufia.store.verification import ledger_status

    status = ledger_status(store, store.ledger.read())
    return {k: status[k] for k in ("head", "entries", "signature", "ok")}


def report_from_store(store, by: str = "task", compare: tuple[str, str] | None = None,
                      include_exact_replays: bool = False, **filters: Any) -> Report:
    """Report over the store's trials that match ``filters`` with the store's annotations applied.

    Exact replays (model 'recorded') are checks that a recording reproduces, not new trials of a
    model: they are left out unless asked for, so they never count twice in a success rate."""
    used = {k: v for k, v in filters.items() if k in FILTER_KEYS and v is not None}
    ignored = None
    if compare is not None and "model" in used:
        # Both sides of a pair must survive the filter; a model filter would remove one of them.
        ignored = used.pop("model")
    annotations = AnnotationLog(Path(store.path)).latest_by_trial()
    report = report_from_index(store.index, annotations, by=by, compare=compare, filters=used,
                               include_exact_replays=include_exact_replays)
    report.ledger = store_ledger_head(store)
    if ignored is not None:
        report.tables[0].notes.append(f"--model {ignored} was ignored: the sides of --compare choose the models.")
    return report
