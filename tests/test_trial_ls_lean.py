"""`sufia trial ls` reads rows straight from the index (store/listing.py): the same output, text and
JSON, as the TrialSummary path (Store.trials) on a real store of recorded trials (failures, a
transfer, an interrupted trial, replays, a deleted file), with filters; and an index of an older
layout still goes through Store.open, which rebuilds it from the files."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys

import pytest
from report_trials import pair_specs, record_trial, table1_specs

from sufia.cli.trial_ls import LS_COLUMNS, ls_row, plain_columns
from sufia.store.listing import LISTING_FIELDS
from sufia.store.store import INDEX_FILE, Store
from sufia.store.summary import TrialSummary


@pytest.fixture(scope="module")
def known_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("ls-store") / "store"
    with Store.open(path, create=True) as store:
        for spec in table1_specs()[:12] + table1_specs()[30:] + pair_specs()[:8]:
            record_trial(store, spec)
        store.trial_file("t1-003").unlink()  # listed as 'missing'
    return path


def sufia(*args, env=None) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", "sufia.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "MUJOCO_GL": "egl", **(env or {})})
    assert done.returncode == 0, done.stderr
    return done


def reference(store_path, **filters) -> list[TrialSummary]:
    with Store.open(store_path) as store:
        return store.trials(**filters)


def test_listing_fields_are_the_summary_fields():
    assert tuple(TrialSummary.model_fields) == LISTING_FIELDS


@pytest.mark.parametrize("filters", [{}, {"task": "shunt_insertion", "outcome": "failure"}, {"parent": "p-orig-01"},
                                     {"model": "gpt-4", "variant": "N1"}])
def test_ls_prints_what_the_summaries_say(known_store, filters):
    args = [a for k, v in filters.items() for a in (f"--{k}", v)]
    expected = reference(known_store, **{("parent_id" if k == "parent" else k): v for k, v in filters.items()})
    assert expected, "the filter must select some trials"
    listed = json.loads(sufia("trial", "ls", "--store", known_store, "--format", "json", *args).stdout)
    assert listed == {"trials": [t.model_dump(mode="json") for t in expected]}
    text = sufia("trial", "ls", "--store", known_store, *args).stdout
    assert text == plain_columns(LS_COLUMNS, [ls_row(t.model_dump()) for t in expected]) + "\n"
    if not filters:
        statuses = {t["id"]: t["status"] for t in listed["trials"]}
        assert statuses["t1-003"] == "missing" and statuses["t1-004"] == "complete"
        assert {t["outcome"] for t in listed["trials"]} >= {"success", "failure", "transferred", "interrupted"}


def test_an_index_of_an_older_layout_is_rebuilt_then_listed(known_store, tmp_path):
    copy = tmp_path / "store"
    subprocess.run(["cp", "-a", str(known_store), str(copy)], check=True)
    with sqlite3.connect(copy / INDEX_FILE) as db:
        db.execute("DELETE FROM trials WHERE id = 't1-000'")  # only a rebuild from the files brings it back
        db.execute("PRAGMA user_version=1")
    listed = json.loads(sufia("trial", "ls", "--store", copy, "--format", "json").stdout)["trials"]
    rebuilt = [t.model_dump(mode="json") for t in reference(copy)]
    # t1-000 is back from its file; t1-003's row went with its file (a rebuild indexes the files there are).
    assert listed == rebuilt and [t["id"] for t in listed] == [t.id for t in reference(known_store) if t.id != "t1-003"]
    with sqlite3.connect(copy / INDEX_FILE) as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] > 1


def test_ls_json_writes_any_text_and_number_as_the_summary_says(tmp_path):
    """The JSON stored for `trial ls` when a trial is indexed: quotes, backslashes, control characters and
    non-ASCII text in the text and JSON columns, floats that need 17 digits, an infinite one (null), a missing bool."""
    from report_trials import TrialSpec

    texts = ['quote " back \\ slash', "control \x00\x01\b\t\n\f\r\x1f\x7f end", "ünïcødé ✓ 😀 \u2028", ""]
    summaries = []
    for i, text in enumerate(texts):
        summary = TrialSpec(f"odd-{i}", "needle_lift", "gpt-4", i, reason=text, started_at=f"2026-01-01T00:00:0{i}+00:00").summary()
        summaries.append(summary.model_copy(update={
            "host": text, "instruction": text, "file_sha256": text or None, "success": [True, False, None, True][i],
            "changes": {"k" + text: [text, 0.1 + 0.2, None, True]}, "versions": {"é": text},
            "llm_latency_s": [0.1 + 0.2, float("inf"), 1e-7, 1e22][i], "sim_time_s": [1 / 3, -0.0, 5e-324, 123456789.123][i]}))
    path = tmp_path / "store"
    with Store.open(path, create=True) as store:
        store.index.put_trials((summary, {}) for summary in summaries)
    listed = json.loads(sufia("trial", "ls", "--store", path, "--format", "json").stdout)["trials"]
    expected = [dict(s.model_dump(mode="json"), status="missing") for s in summaries]
    expected[1]["llm_latency_s"] = None  # JSON has no infinity
    assert listed == expected and listed[0]["llm_latency_s"] == 0.1 + 0.2


@pytest.fixture(scope="module")
def many_trials(tmp_path_factory):
    """250 indexed trials (rows only: their files are missing), more than a terminal table shows."""
    from report_trials import TrialSpec

    path = tmp_path_factory.mktemp("ls-many") / "store"
    specs = [TrialSpec(f"m-{i:03d}", "needle_lift", "gpt-4", i, started_at=f"2026-01-01T00:{i // 60:02d}:{i % 60:02d}+00:00")
             for i in range(250)]
    with Store.open(path, create=True) as store:
        store.index.put_trials((spec.summary(), {}) for spec in reversed(specs))  # insertion order is not the order
    return path, [spec.id for spec in specs]


def test_ls_at_a_terminal_shows_the_newest_trials_and_says_how_many_are_left_out(many_trials):
    from sufia.cli.trial_ls import TERMINAL_ROWS

    path, ids = many_trials
    terminal = {"TTY_COMPATIBLE": "1", "COLUMNS": "200"}
    shown = sufia("trial", "ls", "--store", path, env=terminal)
    assert f"the newest {TERMINAL_ROWS} of 250 trial(s)" in shown.stdout
    assert ids[-TERMINAL_ROWS] in shown.stdout and ids[-TERMINAL_ROWS - 1] not in shown.stdout
    assert shown.stdout.index(ids[-TERMINAL_ROWS]) < shown.stdout.index(ids[-1])  # still oldest first
    assert f"{250 - TERMINAL_ROWS} older trial(s) not shown: --limit 0 lists every one" in shown.stderr
    every = sufia("trial", "ls", "--store", path, "--limit", "0", env=terminal)
    assert "250 trial(s)" in every.stdout and ids[0] in every.stdout and "not shown" not in every.stderr
    # Piped, the table and the JSON list every trial unless --limit says otherwise.
    assert [json.loads(sufia("trial", "ls", "--store", path, "--format", "json").stdout)["trials"][i]["id"]
            for i in (0, -1)] == [ids[0], ids[-1]]
    assert len(sufia("trial", "ls", "--store", path).stdout.splitlines()) == 251
    newest = json.loads(sufia("trial", "ls", "--store", path, "--format", "json", "--limit", "5").stdout)["trials"]
    assert [t["id"] for t in newest] == ids[-5:]
    assert sufia("trial", "ls", "--store", path, "--limit", "3").stdout.splitlines()[1].startswith(ids[-3])


def test_ls_limit_below_zero_is_refused(many_trials):
    done = subprocess.run([sys.executable, "-m", "sufia.cli", "trial", "ls", "--store", str(many_trials[0]), "--limit", "-1"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--limit" in done.stderr and not done.stdout
