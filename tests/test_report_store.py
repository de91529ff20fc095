"""Reports computed from a real store of known trials, recorded through the real TrialRecorder,
through the real CLI; annotations change the classification and survive a reindex."""

import json
import re
import shutil
import subprocess

import pytest
from report_trials import PAIR_P_VALUE, TrialSpec, pair_specs, record_trial, run_cli, table1_specs, table2_specs

from sufia.reports.stats import wilson_interval
from sufia.store.store import Store


@pytest.fixture(scope="module")
def known_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("report-store") / "store"
    store = Store.open(path, create=True)
    for spec in table1_specs() + pair_specs() + table2_specs():
        record_trial(store, spec)
    return path


cli = run_cli


def report_json(store_path, *args):
    result = cli("report", "--store", str(store_path), "--format", "json", *args)
    assert result.exit_code == 0, result.message
    return json.loads(result.stdout)


def test_table1_from_real_store(known_store):
    document = report_json(known_store, "--task", "vessel_dilation")
    (row,) = document["tables"][0]["rows"]
    assert (row["task"], row["n"], row["successes"]) == ("vessel_dilation", 10, 6)
    assert (row["planning_failures"], row["execution_failures"], row["excluded"]) == (3, 1, 1)
    assert (row["ci_low"], row["ci_high"]) == pytest.approx(wilson_interval(6, 10))
    assert (row["planning_steps_min"], row["planning_steps_max"]) == (6, 8)
    assert row["llm_calls"] == 10 and row["tokens"] == 10 * 140
    everything = {(r["task"], r["model"]): r for r in report_json(known_store)["tables"][0]["rows"]}
    assert everything[("needle_lift", "reference (scripted baseline)")]["successes"] == 10
    assert everything[("needle_handover", "gpt-4")]["planning_failures"] == 1
    assert everything[("shunt_insertion", "gpt-4")]["handed_back"] == 1


def test_table2_and_paired_comparison_from_real_store(known_store):
    rows = {r["row"]: r for r in report_json(known_store, "--by", "variant", "--model", "gpt-4", "--task", "needle_lift")
            ["tables"][0]["rows"]}
    assert [rows["langsam"][f"N{i}"]["successes"] for i in range(1, 6)] == [4, 5, 4, 3, 3]
    compare = report_json(known_store, "--compare", "gpt-4", "mixtral")
    total = compare["tables"][0]["rows"][-1]
    assert (total["pairs"], total["a_success_b_failure"], total["a_failure_b_success"]) == (12, 4, 1)
    assert total["mcnemar_exact_p"] == pytest.approx(PAIR_P_VALUE)


def test_latex_markdown_csv_and_table_formats(known_store, monkeypatch, fresh_cli_consoles):
    # A wide terminal: cells are not folded. By COLUMNS, read by the console made in this test, not by
    # setting the console's width: undoing that would pin the width it had to the process's console.
    monkeypatch.setenv("COLUMNS", "240")
    latex = cli("report", "--store", str(known_store), "--by", "model", "--format", "latex")
    assert latex.exit_code == 0
    assert r"\toprule" in latex.stdout and r"reference (scripted baseline)" in latex.stdout
    assert r"\begin{tabular}" in latex.stdout and r"\end{table}" in latex.stdout
    for fmt in ("md", "csv", "table"):
        result = cli("report", "--store", str(known_store), "--format", fmt, "--task", "needle_handover")
        assert result.exit_code == 0 and "needle_handover" in result.stdout and "90 %" in result.stdout


def test_bad_filters_and_store_are_clear_errors(known_store, tmp_path):
    result = cli("report", "--store", str(known_store), "--by", "colour")
    assert result.exit_code == 2 and "colour" in result.message
    result = cli("report", "--store", str(known_store), "--compare", "shape:round", "gpt-4")
    assert result.exit_code == 2 and "shape:round" in result.message


def test_html_report_embeds_tables_plots_and_failed_frames(known_store, tmp_path):
    out = tmp_path / "report.html"
    result = cli("report", "--store", str(known_store), "--format", "html", "--out", str(out))
    assert result.exit_code == 0, result.message
    html = out.read_text()
    assert html.count("<svg") >= 2  # success rates with intervals, latency distributions
    # every failed, handed-back trial of Table I records frames: 1 + 4 + 4 of them
    assert html.count('class="thumb"') == 9
    assert "data:image/png;base64," in html
    assert not re.search(r'(src|href)="(https?:|//|file:)|<link |<script', html)  # self-contained
    assert "without recorded camera frames" not in html
    assert "have no recorded camera frames" in html  # the pair and variant trials record none: said, not hidden


def test_annotation_changes_classification_and_survives_reindex(tmp_path):
    path = tmp_path / "store"
    store = Store.open(path, create=True)
    specs = [s for s in table1_specs() if s.task == "vessel_dilation"]
    for spec in specs:
        record_trial(store, spec)
    lost_grasp = next(s for s in specs if "grasp lost" in s.reason)
    wrong_target = next(s for s in specs if "wrong target" in s.reason)

    def counts():
        (row,) = report_json(path)["tables"][0]["rows"]
        return row["n"], row["planning_failures"], row["execution_failures"]

    assert counts() == (10, 3, 1)
    for verdict in ("planning", "execution"):  # a later entry supersedes the earlier one
        result = cli("audit", "annotate", lost_grasp.id, "--store", str(path), "--reviewer", "dr-a",
                     "--verdict", verdict, "--reason", f"re-read the frames: {verdict}")
        assert result.exit_code == 0, result.message
    result = cli("audit", "annotate", lost_grasp.id, "--store", str(path), "--reviewer", "dr-b",
                 "--verdict", "planning", "--reason", "jaw never closed around the rim: wrong grasp pose")
    assert counts() == (10, 4, 0)
    cli("audit", "annotate", wrong_target.id, "--store", str(path), "--reviewer", "dr-b",
        "--verdict", "excluded", "--reason", "scene spawned inside the clamp")
    assert counts() == (9, 3, 0)
    store.reindex()  # the index is rebuilt from the MCAP files; annotations live outside it
    assert counts() == (9, 3, 0)
    document = report_json(path)
    entry = next(t for t in document["trials"] if t["id"] == lost_grasp.id)
    assert entry["automatic_classification"] == "execution" and entry["classification"] == "planning"
    assert entry["annotation"]["reviewer"] == "dr-b" and entry["annotation"]["seq"] == 2
    result = cli("audit", "annotate", "no-such-trial", "--store", str(path), "--reviewer", "x", "--verdict", "planning",
                 "--reason", "y")
    assert result.exit_code == 2 and "no-such-trial" in result.message


def test_same_store_same_bytes_in_every_format(known_store, tmp_path):
    for fmt in ("html", "json", "latex", "csv", "md"):
        first, second = tmp_path / f"1.{fmt}", tmp_path / f"2.{fmt}"
        for out in (first, second):
            assert cli("report", "--store", known_store, "--format", fmt, "--out", out).exit_code == 0
        assert first.read_bytes() == second.read_bytes(), fmt


def test_compare_labels_the_scripted_side_and_says_what_it_ignored(tmp_path):
    store = Store.open(tmp_path / "s", create=True)
    original = table1_specs()[0]  # needle_lift, reference
    replay = TrialSpec("replay-0", original.task, "gpt-4", original.seed, variant=original.variant,
                       parent_id=original.id, outcome="failure", reason="wrong target")
    for spec in (original, replay):
        record_trial(store, spec)
    document = report_json(tmp_path / "s", "--compare", "reference", "gpt-4", "--model", "gpt-4")
    table = document["tables"][0]
    assert "A model:reference (scripted baseline)" in [c["label"] for c in table["columns"]]
    assert any("--model gpt-4 was ignored" in note for note in table["notes"])
    assert table["rows"][-1]["a_success_b_failure"] == 1 and table["rows"][-1]["mcnemar_exact_p"] == 1.0


def test_json_on_stdout_only_in_a_real_process(known_store, tmp_path):
    import sys

    def sufia(*args):
        return subprocess.run([sys.executable, "-c", "from sufia.cli.main import main; main()", *map(str, args)],
                              capture_output=True, text=True, timeout=120)

    result = sufia("report", "--store", known_store, "--format", "json", "--by", "model")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["by"] == "model"  # nothing but the document on stdout
    out = tmp_path / "r.html"
    written = sufia("report", "--store", known_store, "--format", "html", "--out", out)
    assert written.returncode == 0 and written.stdout == "" and str(out.name) in written.stderr
    missing = sufia("report", "--store", tmp_path / "nowhere")
    assert missing.returncode == 2 and "nowhere" in missing.stderr


def test_html_comparison_plots_both_sides(known_store, tmp_path):
    out = tmp_path / "compare.html"
    assert cli("report", "--store", known_store, "--compare", "gpt-4", "mixtral", "--format", "html", "--out", out).exit_code == 0
    html = out.read_text()
    assert html.count("<svg") == 2 and "A model:gpt-4" in html and "0.375" in html


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex is not installed (texlive-latex-recommended)")
def test_latex_compiles(known_store, tmp_path):
    parts = [r"\documentclass{article}\usepackage{booktabs}\usepackage{graphicx}\usepackage{amssymb}\begin{document}"]
    for args in (("--by", "task"), ("--by", "model"), ("--by", "variant"), ("--compare", "gpt-4", "mixtral")):
        parts.append(cli("report", "--store", known_store, "--format", "latex", *args).stdout)
    (tmp_path / "t.tex").write_text("\n".join(parts) + "\n\\end{document}\n")
    result = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout[-2000:]
    assert (tmp_path / "t.pdf").stat().st_size > 1000
