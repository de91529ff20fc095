"""The report's numbers, counted by the index's database.

SQLAlchemy Core statements that run alike on SQLite and PostgreSQL: Python only folds, sorts and
formats the few aggregated rows that come back (one per configuration and exclusion cause, one
per comparison outcome), so a report over 100,000 trials costs what the database's GROUP BY costs.
What they count is what configuration.py, tables.py, compare.py and failure.py document:

* a trial's classification: the automatic one derived when it was indexed (store/derived.py),
  overridden by the latest reviewer verdict (the annotation logs, joined as a JSON parameter);
* its configuration: task x model label x prompt label x perception x variant;
* its scenario: the root of its replay chain among the selected trials (a recursive CTE over
  parent_id), so a scenario counts once per configuration (its earliest trial, a window
  function) and a comparison pairs the earliest trial of each side in a scenario (GROUP BY).

Trials are ordered oldest first, ties by id, in byte order on every database (as `trial ls`).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import JSON, Integer, String, and_, case, cast, func, literal, literal_column, null, or_, select, union_all
from sqlalchemy.sql.elements import ColumnElement

from sufia.reports.configuration import SCRIPTED_LABEL, default_instruction
from sufia.reports.failure import ERROR_LIMIT, NOT_COUNTED, ClassifiedTrial
from sufia.reports.stats import median_or_none
from sufia.reports.taxonomy import COUNTED_EVENTS, categorize
from sufia.store.index import SUMMARY_FIELDS, ConfigurationRow, EventRow, Index, TrialRow
from sufia.store.summary import TrialSummary

TRIALS = TrialRow.__table__
EVENTS = EventRow.__table__
CONFIGURATIONS = ConfigurationRow.__table__
MAX_CHAIN = 1000  # replays of replays followed this deep: far beyond any real chain, a guard against a cycle
CONFIGURATION = ("task", "model_label", "prompt_label", "perception", "variant_label")
"""The columns of a configuration (configuration.py's DIMENSIONS) in the classified trials."""
DIMENSION_COLUMNS = dict(zip(("task", "model", "prompt", "perception", "variant"), CONFIGURATION))
PAIR_OUTCOMES = ("both_success", "both_failure", "a_success_b_failure", "a_failure_b_success")
Side = Callable[[Any], ColumnElement]
"""A comparison side as a condition on a trial's columns (compare.Side.condition)."""


@dataclass(frozen=True)
class Selection:
    """The trials a report covers, and the reviewer verdicts that override their classification."""

    filters: dict[str, Any] = field(default_factory=dict)  # index column -> value
    include_exact_replays: bool = False
    verdicts: dict[str, str] = field(default_factory=dict)  # trial id -> latest verdict
    variants_only: bool = False  # Table II: trials of tasks with needle variants only


@dataclass
class GroupCounts:
    """What a table shows of a group of trials (each scenario once per configuration), summable."""

    trials: int = 0  # kept trials, counted or not
    n: int = 0
    successes: int = 0
    planning: int = 0
    execution: int = 0
    handed_back: int = 0
    steps_min: int | None = None
    steps_max: int | None = None
    llm_calls: int = 0
    tokens: int = 0
    latency_s: float = 0.0
    reviewed: int = 0
    errors: int = 0
    error_limit: int = 0
    wall_median_s: float | None = None  # of the counted trials; unknown (None) once groups are merged
    excluded_causes: Counter = field(default_factory=Counter)
    taxonomy: Counter = field(default_factory=Counter)

    def add(self, other: GroupCounts) -> None:
        for name in ("trials", "n", "successes", "planning", "execution", "handed_back", "llm_calls", "tokens",
                     "latency_s", "reviewed", "errors", "error_limit"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for name, pick in (("steps_min", min), ("steps_max", max)):
            mine, theirs = getattr(self, name), getattr(other, name)
            setattr(self, name, theirs if mine is None else mine if theirs is None else pick(mine, theirs))
        self.excluded_causes.update(other.excluded_causes)
        self.taxonomy.update(other.taxonomy)
        self.wall_median_s = None

    @classmethod
    def merged(cls, groups) -> GroupCounts:
        total = cls()
        for group in groups:
            total.add(group)
        return total


@dataclass
class ConfigurationCounts:
    groups: dict[tuple[str, ...], GroupCounts]  # configuration -> its counts
    repeats_dropped: int
    trials: int  # every selected trial, repeats of a scenario included
    row_medians: dict[tuple[str, ...], float | None]  # table row -> median wall time of its counted trials
    prompts: dict[str, dict[str, str]]  # prompt label -> template sha256 and instruction of its latest trial


@dataclass
class PairCounts:
    """The outcome of pairing: counts per task of paired scenarios, what was not paired, the flips."""

    by_task: dict[str, dict[str, int]]  # task -> both_success, both_failure, a_success_b_failure, a_failure_b_success
    only_a: int
    only_b: int
    mismatched: int
    excluded_causes: Counter
    a_scripted: bool  # every paired A (B) trial is the scripted baseline
    b_scripted: bool
    flips: list[dict[str, Any]]  # each flipped pair: ids, task, seed, variant, successes, classifications


def _count_if(condition: ColumnElement) -> ColumnElement:
    return func.coalesce(func.sum(case((condition, 1), else_=0)), 0)


def _sum_if(condition: ColumnElement, value: ColumnElement, zero: Any = 0) -> ColumnElement:
    return func.coalesce(func.sum(case((condition, value), else_=zero)), zero)


class _Median:
    """SQLite aggregate sufia_median(x): statistics.median of the non-NULL values (PostgreSQL: percentile_disc)."""

    def __init__(self) -> None:
        self.values: list[float] = []

    def step(self, value: float | None) -> None:
        if value is not None:
            self.values.append(value)

    def finalize(self) -> float | None:
        return median_or_none(self.values)


class ReportQueries:
    """The statements of one report over ``index`` (SQLite or PostgreSQL); each method returns plain values."""

    def __init__(self, index: Index, selection: Selection):
        self.index = index
        self.dialect = index.dialect
        self.selection = selection
        self._defaults: dict[str, str | None] | None = None
        self._shallow: bool | None = None
        self._walk: Any = None
        self._keys: dict[int, tuple[str, ...]] | None = None  # configuration key -> labels (_configuration_labels)
        self._canonical: dict[int, int] = {}  # key -> the key standing for the same labels, where another does
        self._trial_count: int | None = None

    def with_variants_only(self) -> ReportQueries:
        selection = Selection(self.selection.filters, self.selection.include_exact_replays, self.selection.verdicts, True)
        return ReportQueries(self.index, selection)

    @contextmanager
    def _connect(self, oldest_first: bool = False) -> Iterator[Any]:
        """A connection for the report's statements; ``oldest_first``: for a statement that lists every selected
        trial oldest first (_oldest_first), which PostgreSQL then reads in the order of its byte-order index."""
        with self.index.engine.connect() as conn:
            if self.dialect == "sqlite":
                raw: Any = conn.connection.driver_connection
                raw.create_aggregate("sufia_median", 1, _Median)
            elif self.dialect == "postgresql":
                # The planner's row estimates for these nested aggregates are far off, which makes it JIT-compile
                # them: measured 6 s of compiling for a 0.5 s query over 100,000 trials.
                conn.exec_driver_sql("SET LOCAL jit = off")
                # The default 4 MB makes the GROUP BY sort of 100,000 trials spill to disk (EXPLAIN ANALYZE: an
                # external merge of 13 MB); this transaction's sorts stay in memory.
                conn.exec_driver_sql("SET LOCAL work_mem = '64MB'")
                if oldest_first:
                    # At the default random_page_cost (4) the planner reads every trial and sorts them (~45 ms of the
                    # ~125 ms the JSON report's trial list takes over 100,000 trials, EXPLAIN ANALYZE) rather than read
                    # them in ix_trials_started_at_id_bytes's order (~80 ms, no sort): the trials are written in about
                    # that order, so the index scan reads the table nearly in sequence. Only for these statements: the
                    # GROUP BYs, given a cheap index scan, pick ones that cost them ~40 % more.
                    conn.exec_driver_sql("SET LOCAL random_page_cost = 1.1")
            yield conn

    # ---------------------------------------------------------------- building blocks
    def _where(self, table: Any) -> list[ColumnElement]:
        conditions = [table.c[name] == value for name, value in self.selection.filters.items()]
        if not self.selection.include_exact_replays:
            conditions.append(table.c.provider != "recorded")
        if self.selection.variants_only:
            conditions.append(table.c.variant.is_not(None))
        return conditions

    def _bytes(self, expression: Any) -> Any:
        """Compared byte by byte, as SQLite and Python compare strings (PostgreSQL's default follows the locale)."""
        return expression.collate("C") if self.dialect == "postgresql" else expression

    def _oldest_first(self, columns: Any) -> list[Any]:
        return [self._bytes(columns.started_at), self._bytes(columns.id)]

    def _contains(self, expression: Any, text: str) -> ColumnElement:
        """Case-sensitive substring test (SQLite's LIKE ignores ASCII case)."""
        if self.dialect == "sqlite":
            return func.instr(expression, text) > 0
        return func.strpos(expression, text) > 0

    def _median(self, value: Any) -> ColumnElement:
        if self.dialect == "sqlite":
            return func.sufia_median(value)
        # percentile_disc gives the lower middle value ascending and the upper one descending: their mean is the median.
        low = func.percentile_disc(0.5).within_group(value)
        high = func.percentile_disc(0.5).within_group(value.desc())
        return (low + high) / 2

    def _latest_key(self, columns: Any) -> ColumnElement:
        """The group's latest (started_at, id) as one string, ordered as the pair is: started_at holds no
        character below \x01, so the separator sorts a shorter timestamp first, as a tuple does."""
        return func.max(self._bytes(columns.started_at + "\x01" + columns.id))

    @staticmethod
    def _model_label(t: Any) -> ColumnElement:
        return case((t.imported, t.model + " (imported recording)"), (t.scripted, t.model + f" ({SCRIPTED_LABEL})"),
                    else_=t.model)

    def _default_instructions(self, conn: Any) -> dict[str, str | None]:
        if self._defaults is None:
            # Every indexed configuration's task: a default for a task not selected changes no label.
            tasks = conn.execute(select(CONFIGURATIONS.c.task).distinct()).scalars().all()
            self._defaults = {task: default_instruction(task) for task in tasks}
        return self._defaults

    def _labels(self, conn: Any, t: Any) -> list[ColumnElement]:
        """The configuration labels (CONFIGURATION) of the rows of ``t``: the trials or the configurations table."""
        defaults = self._default_instructions(conn)
        short = func.substr(t.prompt_sha256, 1, 8)
        default_instruction_used = or_(t.instruction == "", *(
            and_(t.task == task, t.instruction == text) for task, text in sorted(defaults.items()) if text is not None))
        prompt_label = case((default_instruction_used, short), else_=short + "+" + func.substr(t.instruction_sha256, 1, 6))
        return [t.task, self._model_label(t).label("model_label"), prompt_label.label("prompt_label"), t.perception,
                func.coalesce(t.variant, "–").label("variant_label")]

    def _configuration_labels(self, conn: Any) -> dict[int, tuple[str, ...]]:
        """Each configuration key's labels, computed over the (few) rows of the configurations table. Where
        several keys share their labels (an empty and a default instruction; template hashes alike in their
        first 8 digits) the smallest stands for all (_group_key), as the labels are what a table row is."""
        if self._keys is None:
            keys: dict[tuple[str, ...], list[int]] = {}
            labels = select(CONFIGURATIONS.c.configuration_key, *self._labels(conn, CONFIGURATIONS.c))
            for key, *label in conn.execute(labels):
                keys.setdefault(tuple(label), []).append(key)
            self._keys, self._canonical = {}, {}
            for label, alike in keys.items():
                alike.sort()
                self._keys[alike[0]] = label
                self._canonical.update((other, alike[0]) for other in alike[1:])
        return self._keys

    def _group_key(self, t: Any) -> ColumnElement:
        """A trial's configuration as an integer (``t``: its columns): its key, or the key standing for its labels."""
        if not self._canonical:
            return t.configuration_key
        return case(self._canonical, value=t.configuration_key, else_=t.configuration_key)

    def _verdicts(self) -> Any | None:
        """(trial_id, verdict) rows of the reviewer verdicts: one JSON parameter, however many there are."""
        verdicts = self.selection.verdicts
        if not verdicts:
            return None
        if self.dialect == "sqlite":
            each = func.json_each(json.dumps(verdicts)).table_valued("key", "value")
        else:
            each = func.json_each_text(cast(literal(json.dumps(verdicts), String), JSON)).table_valued("key", "value")
        return select(each.c.key.label("trial_id"), each.c.value.label("verdict")).subquery("verdicts")

    def _chains_are_shallow(self, conn: Any) -> bool:
        """True when no selected trial's selected parent is itself a replay: then every trial's scenario
        (configuration.scenario_of) is its parent_id, or its own id, with no walk up the chain."""
        if self._shallow is None:
            child, parent = TRIALS, TRIALS.alias("parent")
            deep = (select(child.c.id).select_from(child.join(parent, parent.c.id == child.c.parent_id))
                    .where(child.c.parent_id.is_not(None), parent.c.parent_id.is_not(None), *self._where(child),
                           *self._where(parent)).limit(1))
            self._shallow = conn.execute(deep).first() is None
        return self._shallow

    def _scenarios(self) -> Any:
        """trial id -> scenario: configuration.scenario_of, as a recursive walk up parent_id among the selected trials
        (one walk per report: the statements that use it twice share its CTE)."""
        if self._walk is None:
            self._walk = self._scenario_walk()
        return self._walk

    def _scenario_walk(self) -> Any:
        trial, parent, probe = TRIALS, TRIALS.alias("parent"), TRIALS.alias("probe")
        walk = (select(trial.c.id.label("trial"), trial.c.id.label("node"), trial.c.parent_id.label("parent"),
                       literal_column("0", Integer).label("depth"))
                .where(*self._where(trial)).cte("walk", recursive=True))
        walk = walk.union_all(
            select(walk.c.trial, parent.c.id, parent.c.parent_id, walk.c.depth + 1)
            .select_from(walk.join(parent, parent.c.id == walk.c.parent))
            .where(walk.c.depth < MAX_CHAIN, *self._where(parent)))
        parent_selected = select(probe.c.id).where(probe.c.id == walk.c.parent, *self._where(probe)).exists()
        return (select(walk.c.trial, func.coalesce(walk.c.parent, walk.c.node).label("scenario"))
                .where(or_(walk.c.parent.is_(None), ~parent_selected)).subquery("scenarios"))

    def _classified(self, conn: Any, name: str = "classified") -> Any:
        """One row per selected trial: its configuration, scenario, classification and what the tables sum."""
        t = TRIALS
        _task, model_label, prompt_label, _perception, variant_label = self._labels(conn, t.c)
        self._configuration_labels(conn)
        source: Any = t
        verdict: Any = literal(None, String)
        final: Any = t.c.classification
        verdicts = self._verdicts()
        if verdicts is not None:
            source = source.outerjoin(verdicts, verdicts.c.trial_id == t.c.id)
            verdict = verdicts.c.verdict
            # failure.classify: a reviewer reclassifies a failure, never a checked success or an endpoint failure.
            final = case((and_(verdict.in_(("planning", "execution")),
                               t.c.classification.not_in(("success", "infrastructure"))), verdict),
                         (verdict == "excluded", "excluded"), else_=t.c.classification)
        if self._chains_are_shallow(conn):
            scenario: Any = func.coalesce(t.c.parent_id, t.c.id)
        else:
            scenarios = self._scenarios()
            source = source.join(scenarios, scenarios.c.trial == t.c.id)
            scenario = scenarios.c.scenario
        columns = [
            t.c.id, t.c.started_at, t.c.parent_id, t.c.task, t.c.seed, t.c.variant, t.c.model, t.c.perception,
            t.c.prompt_sha256, t.c.instruction, t.c.scripted, t.c.outcome, model_label, prompt_label, variant_label,
            t.c.configuration_key, self._group_key(t.c).label("configuration"),
            t.c.classification.label("automatic"), t.c.classification_rule.label("rule"), final.label("final"),
            verdict.label("verdict"),
            # ClassifiedTrial.excluded_because: the derived cause unless a reviewer changed the classification.
            case((final == t.c.classification, t.c.exclusion_cause), else_="reviewer").label("cause"),
            t.c.planning_steps, t.c.llm_calls, (t.c.prompt_tokens + t.c.completion_tokens).label("tokens"),
            t.c.llm_latency_s, t.c.wall_time_s, t.c.errors,
            or_(t.c.errors >= ERROR_LIMIT, self._contains(t.c.reason, "error limit of")).label("error_limit"),
            scenario.label("scenario"),
        ]
        return select(*columns).select_from(source).where(*self._where(t)).subquery(name)

    def _later_in_scenario(self, conn: Any, partition: Callable[[Any], list[Any]],
                           among: Callable[[Any], list[Any]] = lambda t: []) -> Any | None:
        """Ids of the selected trials (matching ``among``) that are not the earliest of their scenario among the
        trials with the same ``partition`` values (a function of a trial's columns), or None when there are none:
        a ROW_NUMBER window, run only over the scenarios where two such trials meet. With shallow chains a
        trial's scenario is coalesce(parent_id, id), so a GROUP BY over the trials finds those scenarios, and
        usually none. Otherwise every scenario is a candidate."""
        classified = self._classified(conn, "candidate_trials")
        c = classified.c
        conditions = [c.scenario.is_not(None), *among(c)]
        if self._chains_are_shallow(conn):
            t = TRIALS
            scenario = func.coalesce(t.c.parent_id, t.c.id)
            shared = (select(scenario).where(*self._where(t), *among(t.c)).group_by(scenario, *partition(t.c))
                      .having(func.count() > 1))
            if conn.execute(shared.limit(1)).first() is None:
                return None
            conditions = [c.scenario.in_(shared), *among(c)]
        rank = func.row_number().over(partition_by=[*partition(c), c.scenario], order_by=self._oldest_first(c))
        ranked = select(c.id, rank.label("rank")).where(*conditions).subquery("ranked")
        return select(ranked.c.id).where(ranked.c.rank > 1)

    def _counting(self, conn: Any) -> Any:
        """The classified trials with ``kept`` (0 for a repeat of a scenario already counted in its
        configuration), ``counted`` (kept and counted in n) and ``excluded`` (kept, not counted)."""
        classified = self._classified(conn)
        c = classified.c
        later = self._later_in_scenario(conn, lambda t: [self._group_key(t)])
        source: Any = classified
        kept: Any = literal_column("1", Integer)
        if later is not None:
            later = later.subquery("later")
            # A join, not IN: every aggregate that asks "kept?" reads one column instead of repeating the subquery.
            source = classified.outerjoin(later, later.c.id == c.id)
            kept = case((later.c.id.is_(None), 1), else_=0)
        is_kept = kept == 1
        return select(*c, kept.label("kept"),
                      case((and_(is_kept, c.final.not_in(NOT_COUNTED)), 1), else_=0).label("counted"),
                      case((and_(is_kept, c.final.in_(NOT_COUNTED)), 1), else_=0).label("excluded"),
                      case((and_(is_kept, c.final.in_(NOT_COUNTED)), c.cause)).label("excluded_cause"),
                      ).select_from(source).subquery("kept")

    # ---------------------------------------------------------------- the tables' counts
    def trial_count(self) -> int:
        if self._trial_count is None:
            with self._connect() as conn:
                found = conn.execute(select(func.count()).select_from(TRIALS).where(*self._where(TRIALS))).scalar()
                self._trial_count = int(found or 0)
        return self._trial_count

    def configurations(self, row: tuple[str, ...] = CONFIGURATION, taxonomy: bool = False) -> ConfigurationCounts:
        """Counts per configuration, the median wall time per table ``row`` (columns of the classified
        trials), and the latest trial of each prompt label (the prompt legend). One GROUP BY over the
        trials by integer configuration key (and exclusion cause); labels come from the configurations table."""
        with self._connect() as conn:
            kept_trials = self._counting(conn)
            labels_of = self._configuration_labels(conn)
            k = kept_trials.c
            # Grouped by whether a trial is kept and counted too, so that each aggregate is a plain one over its
            # group (a CASE per aggregate and row cost SQLite ~0.2 s more over 100,000 trials) and a configuration's
            # counted trials are one group: its median wall time is that group's.
            statement = select(
                k.configuration, k.kept, k.counted, k.excluded_cause, func.count().label("all_trials"),
                _count_if(k.final == "success").label("successes"),
                _count_if(k.final == "planning").label("planning"),
                _count_if(k.final == "execution").label("execution"),
                _count_if(k.final == "handed_back").label("handed_back"),
                func.min(k.planning_steps).label("steps_min"), func.max(k.planning_steps).label("steps_max"),
                func.sum(k.llm_calls).label("llm_calls"), func.sum(k.tokens).label("tokens"),
                func.sum(k.llm_latency_s).label("latency_s"), _count_if(k.verdict.is_not(None)).label("reviewed"),
                func.sum(k.errors).label("errors"), _count_if(k.error_limit).label("error_limit"),
                self._median(k.wall_time_s).label("wall_median_s"),
                self._latest_key(k).label("latest_prompt"),
            ).group_by(k.configuration, k.kept, k.counted, k.excluded_cause)
            groups: dict[tuple[str, ...], GroupCounts] = {}
            latest: dict[str, str] = {}  # prompt label -> latest key
            repeats = everything = 0
            for found in conn.execute(statement).mappings():
                key = labels_of[found["configuration"]]
                group = groups.setdefault(key, GroupCounts())
                trials = found["all_trials"]
                if found["counted"]:
                    median = found["wall_median_s"]
                    group.add(GroupCounts(trials=trials, n=trials, **{name: found[name] for name in (
                        "successes", "planning", "execution", "handed_back", "steps_min", "steps_max", "llm_calls",
                        "tokens", "latency_s", "reviewed", "errors", "error_limit")}))
                    group.wall_median_s = median
                elif found["kept"]:  # kept, not counted: trials left out of the counts (few), and why
                    median = group.wall_median_s
                    group.add(GroupCounts(trials=trials, reviewed=found["reviewed"]))
                    group.wall_median_s = median
                    group.excluded_causes[found["excluded_cause"]] += trials
                else:
                    repeats += trials
                everything += trials
                label = key[CONFIGURATION.index("prompt_label")]
                if label not in latest or found["latest_prompt"] > latest[label]:
                    latest[label] = found["latest_prompt"]
            self._trial_count = everything  # every selected trial is in one of those rows
            if tuple(row) == CONFIGURATION:
                row_medians = {key: group.wall_median_s for key, group in groups.items()}
            else:
                rows = sorted({tuple(labels[CONFIGURATION.index(name)] for name in row) for labels in labels_of.values()})
                row_of = {key: rows.index(tuple(labels[CONFIGURATION.index(name)] for name in row))
                          for key, labels in labels_of.items()}
                row_key = select(case(row_of, value=k.configuration).label("row"), k.counted, k.wall_time_s).subquery("rows")
                by_row = (select(row_key.c.row, self._median(row_key.c.wall_time_s)).where(row_key.c.counted == 1)
                          .group_by(row_key.c.row))
                row_medians = {rows[found[0]]: found[1] for found in conn.execute(by_row)}
            if taxonomy:
                for configuration, counter in self._taxonomy(conn, kept_trials).items():
                    groups[labels_of[configuration]].taxonomy.update(counter)
            ids = {key.split("\x01", 1)[1]: label for label, key in latest.items()}
            found_prompts = conn.execute(select(TRIALS.c.id, TRIALS.c.prompt_sha256, TRIALS.c.instruction)
                                         .where(TRIALS.c.id.in_(sorted(ids)))).all() if ids else []
        prompts = {ids[trial_id]: {"template_sha256": sha, "instruction": instruction} for trial_id, sha, instruction in found_prompts}
        return ConfigurationCounts(groups, repeats, everything, row_medians, prompts)

    def _taxonomy(self, conn: Any, kept_trials: Any) -> dict[int, Counter]:
        """Error categories, verify mismatches, replans and error-limit endings of the counted trials, per
        configuration key. The database groups the recorded events by message; taxonomy.categorize names each distinct one."""
        k, e = kept_trials.c, EVENTS.c
        statement = (select(k.configuration, e.event, e.message, e.detail, func.count().label("events"))
                     .select_from(kept_trials.join(EVENTS, e.trial_id == k.id))
                     .where(k.counted == 1, e.event.in_(COUNTED_EVENTS))
                     .group_by(k.configuration, e.event, e.message, e.detail))
        counts: dict[int, Counter] = {}
        for key, event, message, detail, events in conn.execute(statement):
            name = categorize(message or "", json.loads(detail or "{}")) if event == "error" else event
            counts.setdefault(key, Counter())[name] += events
        return counts

    # ---------------------------------------------------------------- paired comparison
    def trial_matching_both(self, a: Side, b: Side) -> str | None:
        """The oldest selected trial both sides match (a comparison of such sides means nothing)."""
        with self._connect() as conn:
            return conn.execute(select(TRIALS.c.id).where(*self._where(TRIALS), a(TRIALS.c), b(TRIALS.c))
                                .order_by(*self._oldest_first(TRIALS.c)).limit(1)).scalar()

    def pairs(self, a: Side, b: Side) -> PairCounts:
        """compare.py's pairing: in each scenario, the earliest trial of side A with the earliest of side B."""
        with self._connect() as conn:
            found = None
            if self._chains_are_shallow(conn):
                # Paired first as if no scenario held two trials of one side (the usual case), which the statement
                # counts: where it finds some, the pairing runs again with the window that keeps each side's
                # earliest. This spares the GROUP BY that _later_in_scenario would run to look for them first.
                found = self._pairing_rows(conn, a, b, None)
                if any(row["kind"] == "counts" and max(row["a_most"], row["b_most"]) > 1 for row in found):
                    found = None
            if found is None:
                later = self._later_in_scenario(conn, lambda t: [case((a(t), "A"), (b(t), "B"))], lambda t: [or_(a(t), b(t))])
                found = self._pairing_rows(conn, a, b, later)
            by_task: dict[str, dict[str, int]] = {}
            only: Counter = Counter()
            causes: Counter = Counter()
            scripted = {"a": True, "b": True}
            any_pair = False
            flipped = []
            # The flips in scenario order, sorted here: Python orders strings by code point, which is the byte order
            # of their UTF-8 text (SQLite's and COLLATE "C"'s). PostgreSQL's sort of the 20,000 flipped rows of
            # 100,000 trials cost ~55 ms of the statement's ~360 ms (EXPLAIN ANALYZE); sorted() here ~5 ms.
            for row in sorted((row for row in found if row["kind"] == "flip"), key=lambda row: row["flip_scenario"]):
                a_final, b_final = row["flip_a_final"], row["flip_b_final"]
                flipped.append({
                    "a_id": row["flip_a_id"], "b_id": row["flip_b_id"], "task": row["flip_a_task"],
                    "seed": row["flip_a_seed"], "variant": row["flip_a_variant"],
                    "a_success": a_final == "success", "b_success": b_final == "success",
                    "a_classification": a_final, "b_classification": b_final})
            for row in found:
                if row["kind"] == "flip":
                    continue
                if row["status"] == "pair":
                    any_pair = True
                    by_task[row["task"]] = {name: row[name] for name in PAIR_OUTCOMES}
                    for name in scripted:
                        scripted[name] = scripted[name] and bool(row[f"{name}_scripted"])
                elif row["status"].startswith("excluded"):
                    causes[row["cause"] or "excluded"] += row["scenarios"]
                else:
                    only[row["status"]] += row["scenarios"]
        return PairCounts(by_task, only["only_a"], only["only_b"], only["mismatched"], causes,
                          any_pair and scripted["a"], any_pair and scripted["b"], flipped)

    def _pairing_rows(self, conn: Any, a: Side, b: Side, later: Any | None) -> list[Any]:
        """The pairing's counts per outcome and its flipped pairs, one UNION ALL; ``later``: the ids that are not the
        earliest of their side in their scenario (None: none left out), and each counts row's a_most / b_most: the
        most trials of side A / B one scenario has."""
        c = self._classified(conn).c
        side = case((a(c), "A"), (b(c), "B"))
        first_of_side = [] if later is None else [c.id.not_in(later)]
        side_rows = select(c.scenario, side.label("side"), c.id, c.task, c.seed, c.variant, c.final, c.cause,
                           case((c.scripted, 1), else_=0).label("scripted")
                           ).where(or_(a(c), b(c)), *first_of_side)
        if self.dialect == "postgresql":
            # OFFSET 0 keeps PostgreSQL from pulling the subquery up into the GROUP BY, where it computed the side and
            # the classification again for each of the 16 aggregates that read them: ~40 ms less of the ~300 ms
            # statement over 100,000 trials (EXPLAIN ANALYZE).
            side_rows = side_rows.offset(0)
        sides = side_rows.subquery("sides")
        r = sides.c

        def first(name: str, of: str) -> Any:
            return func.max(case((r.side == of, r[name]))).label(f"{of.lower()}_{name}")

        picked = [first(name, of) for of in ("A", "B") for name in ("id", "task", "seed", "variant", "final", "cause", "scripted")]
        trials_of = [_count_if(r.side == of).label(f"{of.lower()}_trials") for of in ("A", "B")]
        scenarios = select(r.scenario, *picked, *trials_of).group_by(r.scenario).subquery("scenario_sides")
        s = scenarios.c
        status = case(
            (s.b_id.is_(None), "only_a"), (s.a_id.is_(None), "only_b"),
            (or_(s.a_task != s.b_task, s.a_seed != s.b_seed, s.a_variant.is_distinct_from(s.b_variant)), "mismatched"),
            (s.a_final.in_(NOT_COUNTED), "excluded_a"), (s.b_final.in_(NOT_COUNTED), "excluded_b"),
            else_="pair")
        # Computed once for both of its readers (a CTE read twice is materialized by SQLite and PostgreSQL alike;
        # MATERIALIZED says so): the counts per outcome and the flipped pairs, one UNION ALL.
        paired = select(*s, status.label("status")).cte("paired").prefix_with("MATERIALIZED")
        p = paired.c
        a_won, b_won, is_pair = p.a_final == "success", p.b_final == "success", p.status == "pair"
        task = case((is_pair, p.a_task)).label("task")
        cause = case((p.status == "excluded_a", p.a_cause), (p.status == "excluded_b", p.b_cause)).label("cause")
        flip_columns = [p.a_id, p.b_id, p.a_task, p.a_seed, p.a_variant, p.a_final, p.b_final]
        counts = select(
            literal_column("'counts'", String).label("kind"), p.status, task, cause, func.count().label("scenarios"),
            _count_if(and_(a_won, b_won)).label("both_success"),
            _count_if(and_(~a_won, ~b_won)).label("both_failure"),
            _count_if(and_(a_won, ~b_won)).label("a_success_b_failure"),
            _count_if(and_(~a_won, b_won)).label("a_failure_b_success"),
            func.min(p.a_scripted).label("a_scripted"), func.min(p.b_scripted).label("b_scripted"),
            *(cast(null(), column.type).label(f"flip_{column.name}") for column in flip_columns),
            cast(null(), String).label("flip_scenario"),
            func.max(p.a_trials).label("a_most"), func.max(p.b_trials).label("b_most"),
        ).group_by(p.status, task, cause)
        flips = select(
            literal_column("'flip'", String), p.status, cast(null(), String), cast(null(), String),
            *(cast(null(), Integer) for _ in range(5)), cast(null(), Integer), cast(null(), Integer),
            *flip_columns, p.scenario, cast(null(), Integer), cast(null(), Integer),
        ).where(is_pair, p.a_final != p.b_final, or_(a_won, b_won))
        statement = union_all(counts, flips)  # in no order: pairs() sorts the flips
        return conn.execute(statement).mappings().all()

    # ---------------------------------------------------------------- the trials themselves
    def trials(self, annotations: dict[str, Any]) -> list[ClassifiedTrial]:
        """Every selected trial with its classification, oldest first (the html report's lists and plots)."""
        with self._connect(oldest_first=True) as conn:
            classified = self._classified(conn)
            c, t = classified.c, TRIALS.alias("summary")
            statement = (select(*(t.c[name] for name in SUMMARY_FIELDS), c.automatic, c.rule, c.final)
                         .select_from(classified.join(t, t.c.id == c.id)).order_by(*self._oldest_first(c)))
            found = conn.execute(statement).all()
        out = []
        for row in found:
            summary = TrialSummary.model_validate(dict(zip(SUMMARY_FIELDS, row)))
            automatic, rule, final = row[len(SUMMARY_FIELDS):]
            annotation = annotations.get(summary.id)
            out.append(ClassifiedTrial(summary, automatic, rule, final, annotation.model_dump() if annotation else None))
        return out

    def trial_entries(self, annotations: dict[str, Any]) -> list[dict[str, Any]]:
        """The report document's "trials": one object per selected trial, oldest first, built from driver rows."""
        with self._connect(oldest_first=True) as conn:
            c = self._classified(conn).c
            statement = select(c.id, c.task, c.model_label, c.scripted, c.seed, c.variant, c.perception, c.outcome,
                               c.final, c.automatic, c.rule).order_by(*self._oldest_first(c))
            # The driver's own tuples: plain strings and numbers that need no result processing, and SQLAlchemy's
            # Row objects cost ~0.15 s more for 100,000 trials (bench/reports_at_scale.py's JSON report).
            found = conn.execute(statement).cursor.fetchall()
        entries = []
        for trial_id, task, model, scripted, seed, variant, perception, outcome, final, automatic, rule in found:
            annotation = annotations.get(trial_id)
            entries.append({
                "id": trial_id, "task": task, "model": model, "scripted": bool(scripted), "seed": seed, "variant": variant,
                "perception": perception, "outcome": outcome, "classification": final,
                "automatic_classification": automatic, "rule": rule,
                "annotation": annotation.model_dump() if annotation else None,
            })
        return entries
