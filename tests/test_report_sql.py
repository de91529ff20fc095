"""The report counted in SQL (reports/queries.py) equals the former Python aggregation
(tests/report_reference.py), number for number and rendered byte for byte, on SQLite and on a real
PostgreSQL: over trials run through the real simulator (reference trials, a counterfactual replay
under another perception module, an exact replay) and recorded known trials (Table I and II sets,
paired replays, a repeated replay, an infrastructure error, reviewer annotations); with shallow
replay chains (the fast path) and with a replay of a replay (the recursive walk)."""

from __future__ import annotations

import shutil

import pytest
from postgres_server import PostgresServer, postgres_bin
from report_reference import reference_report_from_store
from report_trials import TrialSpec, pair_specs, record_trial, table1_specs, table2_specs

from sufia.reports import render_text
from sufia.reports.annotations import AnnotationLog
from sufia.reports.report import report_from_store
from sufia.store.store import Store

CASES = [
    {}, {"by": "model"}, {"by": "variant"}, {"by": "perception"}, {"by": "prompt"},
    {"task": "needle_lift"}, {"outcome": "failure"}, {"by": "model", "include_exact_replays": True},
    {"compare": ("gpt-4", "mixtral")}, {"compare": ("gpt-4", "claude")},
    {"compare": ("perception:sim-segmentation", "perception:color")},
    {"compare": ("reference", "model:mixtral"), "model": "gpt-4"},
]

EDGE_SPECS = [
    # A second mixtral replay of one scenario: counted once in its row, never paired twice.
    TrialSpec("rep-again-00", "needle_lift", "mixtral", 100, variant="N1", parent_id="p-orig-00", outcome="failure",
              reason="needle dropped", started_at="2026-01-04T00:00:00+00:00", frames=False),
    TrialSpec("infra-00", "needle_lift", "gpt-4", 200, variant="N1", outcome="error",
              reason="infrastructure error (connection refused): the endpoint refused", frames=False,
              started_at="2026-01-05T00:00:00+00:00"),
    TrialSpec("claude-00", "needle_lift", "claude", 101, variant="N1", parent_id="p-orig-01", outcome="success",
              started_at="2026-01-06T00:00:00+00:00", frames=False),
]
# Trials without an instruction: the same prompt label as needle_lift's own instruction, another configuration key.
NO_INSTRUCTION_SPECS = [
    # A third mixtral trial of one scenario, the repeat found across the two keys.
    TrialSpec("no-instr-00", "needle_lift", "mixtral", 100, variant="N1", parent_id="p-orig-00", outcome="success",
              started_at="2026-01-08T00:00:00+00:00", frames=False, instruction=""),
    TrialSpec("no-instr-01", "needle_lift", "gpt-4", 300, variant="N1", outcome="failure", reason="needle dropped",
              started_at="2026-01-08T00:00:01+00:00", frames=False, instruction=""),
    TrialSpec("no-instr-02", "needle_lift", "mixtral", 300, variant="N1", parent_id="no-instr-01", outcome="success",
              started_at="2026-01-08T00:00:02+00:00", frames=False, instruction=""),
]
DEEP_SPEC = TrialSpec("deep-00", "needle_lift", "claude", 102, variant="N1", parent_id="p-rep-02", outcome="failure",
                      reason="grasp lost", started_at="2026-01-07T00:00:00+00:00", frames=False)


@pytest.fixture(scope="session")
def report_stores(tmp_path_factory):
    """(shallow store, store with a replay of a replay): simulator trials, known trials, annotations."""
    from sufia.replay.runner import replay_trial
    from sufia.runner import TrialSpec as RunSpec
    from sufia.runner import run_trial

    path = tmp_path_factory.mktemp("report-sql") / "store"
    with Store.open(path, create=True) as store:
        simulated = [run_trial(RunSpec(task="needle_lift", seed=seed), store).id for seed in (0, 1)]
        replay_trial(store, simulated[0], perception="color")
        replay_trial(store, simulated[1], model="recorded")
        for spec in table1_specs() + pair_specs() + table2_specs() + EDGE_SPECS:
            record_trial(store, spec)
    log = AnnotationLog(path)
    log.append("t1-024", "dr-a", "execution", "the frames show the rim slipping")  # a planning failure, reclassified
    log.append("t1-026", "dr-a", "excluded", "scene spawned inside the clamp")
    log.append("p-rep-03", "dr-b", "excluded", "replayed with a broken cache")
    log.append("t1-000", "dr-b", "planning", "a success stays a success")
    log.append("t1-001", "dr-b", "confirmed", "as the rule says")
    deep = path.parent / "deep-store"
    shutil.copytree(path, deep)
    with Store.open(deep) as store:
        record_trial(store, DEEP_SPEC)
    return path, deep


@pytest.fixture(scope="session")
def postgres():
    if postgres_bin() is None:
        pytest.skip("PostgreSQL is not installed (.ci/run installs it with apt-get)")
    pytest.importorskip("psycopg", reason="psycopg is in the [test] extra")
    with PostgresServer() as server:
        yield server


def assert_same_reports(store: Store) -> None:
    for case in CASES:
        sql, python = report_from_store(store, **case), reference_report_from_store(store, **case)
        assert sql.as_json() == python.as_json(), case
        for render in (render_text.to_markdown, render_text.to_csv, render_text.to_latex, render_text.to_json_text):
            assert render(sql) == render(python), (case, render.__name__)
        assert [t.final for t in sql.trials] == [t.final for t in python.trials]
        assert [t.summary for t in sql.trials] == [t.summary for t in python.trials]


def test_the_fixture_covers_what_the_report_counts(report_stores):
    with Store.open(report_stores[0]) as store:
        document = report_from_store(store).as_json()
        compare = report_from_store(store, compare=("gpt-4", "mixtral")).as_json()["tables"][0]
    notes = " ".join(document["tables"][0]["notes"])
    assert "repeated trial(s) of a scenario" in notes and "connection refused" in str(document["tables"][0]["rows"])
    models = {t["model"] for t in document["trials"]}
    assert {"reference (scripted baseline)", "gpt-4", "mixtral", "claude"} <= models
    assert {t["perception"] for t in document["trials"]} >= {"color", "sim-segmentation", "langsam"}
    assert sum(t["annotation"] is not None for t in document["trials"]) == 5
    assert compare["rows"][-1]["unpaired"]["excluded_causes"] == {"reviewer": 1}


def test_sql_report_equals_the_python_path_on_sqlite(report_stores):
    for path in report_stores:
        with Store.open(path) as store:
            assert_same_reports(store)


def test_sql_report_equals_the_python_path_on_postgres(report_stores, postgres):
    for path in report_stores:
        with Store.open(path, index_url=postgres.new_database()) as store:
            store.reindex()
            assert store.index.dialect == "postgresql"
            assert_same_reports(store)


@pytest.fixture(scope="session")
def no_instruction_store(report_stores, tmp_path_factory):
    """The shallow store and trials without an instruction: configuration keys that share their labels."""
    path = tmp_path_factory.mktemp("report-sql-labels") / "store"
    shutil.copytree(report_stores[0], path)
    with Store.open(path) as store:
        for spec in NO_INSTRUCTION_SPECS:
            record_trial(store, spec)
    return path


def test_configuration_keys_sharing_labels_count_as_one_row(report_stores, no_instruction_store, postgres):
    from sufia.reports.queries import ReportQueries, Selection

    with Store.open(report_stores[0]) as store:
        before = ReportQueries(store.index, Selection()).configurations()
    with Store.open(no_instruction_store) as store:
        queries = ReportQueries(store.index, Selection())
        after = queries.configurations()
        assert queries._canonical, "the fixture has two keys with the same labels"
        # no-instr-00 repeats p-orig-00's mixtral scenario under the other key: left out as a repeat, no new row.
        assert after.repeats_dropped == before.repeats_dropped + 1 and set(after.groups) == set(before.groups)
        assert_same_reports(store)
    with Store.open(no_instruction_store, index_url=postgres.new_database()) as store:
        store.reindex()
        assert_same_reports(store)
