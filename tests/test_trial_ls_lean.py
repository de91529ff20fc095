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
