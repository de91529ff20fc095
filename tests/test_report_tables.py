"""Report computations over known trials: Table I, Table II, model comparison, paired replays,
the failure rule, and every text format. (test_report_store.py repeats this over a real store.)"""

import csv
import io
import json

import pytest
from report_trials import PAIR_P_VALUE, pair_specs, table1_specs, table2_specs

from sufia.errors import UnknownName, UsageError
from sufia.reports import render_text
from sufia.reports.failure import classify_automatic
from sufia.reports.report import build_report
from sufia.reports.stats import wilson_interval


def rows_by(table, *keys):
    return {tuple(row[k] for k in keys): row for row in table.rows}


def test_table1_counts_intervals_and_failure_modes():
    report = build_report([s.summary() for s in table1_specs()], {}, by="task")
    rows = rows_by(report.tables[0], "task")
    expected = {  # task: (n, successes, P, E, handed back, excluded, steps min, steps max)
        "needle_lift": (10, 10, 0, 0, 0, 0, 6, 6),
        "needle_handover": (10, 9, 1, 0, 0, 0, 14, 16),
        "vessel_dilation": (10, 6, 3, 1, 0, 1, 6, 8),
        "shunt_insertion": (11, 7, 3, 0, 1, 0, 8, 9),
    }
    for (task,), row in rows.items():
        n, k, p, e, handed, excluded, low_steps, high_steps = expected[task]
        assert (row["n"], row["successes"]) == (n, k), task
        assert (row["planning_failures"], row["execution_failures"]) == (p, e), task
        assert (row["handed_back"], row["excluded"]) == (handed, excluded), task
        assert (row["planning_steps_min"], row["planning_steps_max"]) == (low_steps, high_steps), task
        assert (row["ci_low"], row["ci_high"]) == pytest.approx(wilson_interval(k, n), abs=1e-12)
    assert rows[("needle_handover",)]["ci_low"] == pytest.approx(0.5958, abs=1e-4)
    assert rows[("vessel_dilation",)]["ci_high"] == pytest.approx(0.8318, abs=1e-4)  # 6/10: 0.3127 to 0.8318
    # cost columns: 2 LLM calls x 10 trials, 140 tokens per call, 0.5 s each
    assert rows[("needle_handover",)]["llm_calls"] == 20
    assert rows[("needle_handover",)]["tokens"] == 20 * 140
    assert rows[("needle_handover",)]["llm_latency_per_call_s"] == pytest.approx(0.5)


def test_scripted_baseline_is_labelled_everywhere():
    summaries = [s.summary() for s in table1_specs()]
    for by in ("task", "model"):
        report = build_report(summaries, {}, by=by)
        text = render_text.to_markdown(report)
        assert "reference (scripted baseline)" in text
        assert "| reference |" not in text


@pytest.mark.parametrize(
    "outcome,errors,failure_mode,reason,expected",
    [
        ("success", 0, None, "ok", "success"),
        ("transferred", 0, None, "handed back", "handed_back"),
        ("interrupted", 0, None, "killed", "excluded"),
        ("failure", 5, "execution", "whatever", "planning"),  # error limit wins over the recorded mode
        ("failure", 0, "execution", "shunt outside vessel", "execution"),
        ("failure", 0, None, "needle dropped during lift", "execution"),
        ("failure", 0, None, "lift height too low: missing step", "planning"),
        ("failure", 0, None, "needle slipped from the jaws", "execution"),
        ("failure", 0, None, "target height never reached", "planning"),  # "reached" is no physics word
        ("failure", 0, None, "target out of reach of PSM2", "execution"),
    ],
)
def test_failure_rule(outcome, errors, failure_mode, reason, expected):
    spec = table1_specs()[0]
    summary = spec.summary().model_copy(update=dict(outcome=outcome, success=outcome == "success", errors=errors,
                                                    failure_mode=failure_mode, reason=reason))
    assert classify_automatic(summary)[0] == expected


def test_table2_variant_by_perception_matches_paper_counts():
    report = build_report([s.summary() for s in table2_specs()], {}, by="variant")
    rows = rows_by(report.tables[0], "row")
    assert [rows[("sim-segmentation",)][f"N{i}"]["successes"] for i in range(1, 6)] == [5, 4, 5, 5, 4]
    assert [rows[("langsam",)][f"N{i}"]["successes"] for i in range(1, 6)] == [4, 5, 4, 3, 3]
    assert all(rows[(p,)][f"N{i}"]["n"] == 5 for p in ("sim-segmentation", "langsam") for i in range(1, 6))
    md = render_text.to_markdown(report)
    assert "| langsam | 4 / 5 | 5 / 5 | 4 / 5 | 3 / 5 | 3 / 5 | 76 % (19/25) | 56.6–88.5 % |" in md


def test_model_comparison_is_models_by_tasks():
    summaries = [s.summary() for s in table1_specs() + pair_specs()]
    table = build_report(summaries, {}, by="model").tables[0]
    rows = rows_by(table, "row")
    assert set(rows) == {("gpt-4",), ("mixtral",), ("reference (scripted baseline)",)}
    assert rows[("gpt-4",)]["needle_lift"] == {**rows[("gpt-4",)]["needle_lift"], "n": 12, "successes": 9}
    assert rows[("reference (scripted baseline)",)]["needle_lift"]["successes"] == 10
    assert rows[("mixtral",)]["needle_lift"]["successes"] == 6


def test_paired_comparison_flips_and_exact_mcnemar():
    report = build_report([s.summary() for s in pair_specs()], {}, compare=("gpt-4", "model:mixtral"))
    total = report.tables[0].rows[-1]
    assert total["task"] == "all"
    assert total["pairs"] == 12
    assert (total["both_success"], total["both_failure"]) == (5, 2)
    assert (total["a_success_b_failure"], total["a_failure_b_success"]) == (4, 1)
    assert total["mcnemar_exact_p"] == pytest.approx(PAIR_P_VALUE, rel=1e-12)
    assert len(total["flips"]) == 5
    assert {f["a_id"] for f in total["flips"] if f["a_success"]} == {f"p-orig-{i:02d}" for i in range(7, 11)}
    flips = report.tables[1]
    assert [r["direction"] for r in flips.rows].count("A ✗ → B ✓") == 1 and len(flips.rows) == 5
    assert {r["b_id"] for r in flips.rows if r["direction"] == "A ✗ → B ✓"} == {"p-rep-11"}


def test_compare_side_errors_name_the_value():
    summaries = [s.summary() for s in pair_specs()]
    with pytest.raises(UsageError, match="colour:red"):
        build_report(summaries, {}, compare=("colour:red", "mixtral"))
    with pytest.raises(UsageError, match="matches both sides"):
        build_report(summaries, {}, compare=("gpt-4", "perception:sim-segmentation"))
    with pytest.raises(UnknownName, match="'seed'"):
        build_report(summaries, {}, by="seed")


def test_formats_render_the_same_numbers():
    report = build_report([s.summary() for s in table1_specs()], {}, by="task")
    latex = render_text.to_latex(report)
    assert r"\toprule" in latex and r"\midrule" in latex and r"\bottomrule" in latex
    # A row names its configuration; the variant varies here (N1 for the lift, none for the handover).
    assert r"needle\_handover & gpt-4 & -- & 90 \% (9/10) & 59.6--98.2 \%" in latex
    parsed = list(csv.reader(io.StringIO(render_text.to_csv(report))))
    handover = next(r for r in parsed if r[1] == "needle_handover")
    assert handover[3:9] == ["–", "90 % (9/10)", "59.6–98.2 %", "14 - 16", "1", "0"]
    doc = json.loads(render_text.to_json_text(report))
    assert (doc["format"], doc["version"]) == ("sufia-report", 1)
    assert {r["task"]: r["successes"] for r in doc["tables"][0]["rows"]}["shunt_insertion"] == 7
    assert "planning or execution failure" in doc["classification_rule"]
    assert render_text.to_markdown(report) == render_text.to_markdown(build_report(
        [s.summary() for s in table1_specs()], {}, by="task"))  # deterministic
