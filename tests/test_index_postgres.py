"""The index on a real PostgreSQL server: reindex into it, the same listings and reports as SQLite,
concurrent writers from several processes, and a sweep recorded into it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from postgres_server import PostgresServer, postgres_bin
from report_trials import pair_specs, record_trial, table1_specs

from sufia.reports.report import report_from_store
from sufia.store.store import Store

pytest.importorskip("psycopg", reason="psycopg is in the [test] extra")


@pytest.fixture(scope="session")
def postgres():
    if postgres_bin() is None:
        pytest.skip("PostgreSQL is not installed (.ci/run installs it with apt-get)")
    with PostgresServer() as server:
        yield server


@pytest.fixture(scope="module")
def known_store(tmp_path_factory):
    """Trials of Table I and of a paired comparison, recorded through the real recorder (SQLite index)."""
    path = tmp_path_factory.mktemp("pg-store") / "store"
    with Store.open(path, create=True) as store:
        for spec in table1_specs()[:20] + pair_specs():
            record_trial(store, spec)
    return path


def _sufia(*args, env=None):
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MUJOCO_GL": "egl", **(env or {})})


def test_reindex_into_postgres_gives_the_same_index_listings_and_reports(known_store, postgres):
    url = postgres.new_database()
    with Store.open(known_store, index_url=url) as on_postgres, Store.open(known_store) as on_sqlite:
        assert on_postgres.index.dialect == "postgresql" and on_postgres.trials() == []
        report = on_postgres.reindex()
        assert len(report.indexed) == len(on_sqlite.trials()) == 44
        assert on_postgres.index.dump() == on_sqlite.index.dump()
        assert on_postgres.trials() == on_sqlite.trials()
        assert on_postgres.trials(task="needle_lift", outcome="success") == on_sqlite.trials(task="needle_lift", outcome="success")
        assert on_postgres.trials(where={"seed": 1}) == on_sqlite.trials(where={"seed": 1})
        for kwargs in ({}, {"by": "model"}, {"compare": ("gpt-4", "mixtral")}):
            assert report_from_store(on_postgres, **kwargs).as_json() == report_from_store(on_sqlite, **kwargs).as_json()
    # Through the CLI, with the URL in the environment as a user on a cluster sets it.
    for args in (("trial", "ls"), ("report",), ("report", "--compare", "gpt-4", "mixtral")):
        sqlite_run = _sufia(*args, "--store", str(known_store), "--format", "json")
        postgres_run = _sufia(*args, "--store", str(known_store), "--format", "json", env={"SUFIA_INDEX_URL": url})
        assert sqlite_run.returncode == postgres_run.returncode == 0, postgres_run.stderr
        assert json.loads(postgres_run.stdout) == json.loads(sqlite_run.stdout)
    assert (known_store / "index.sqlite").stat().st_size > 0  # the SQLite index is still there



def test_trial_ls_on_postgres_prints_what_the_summaries_say(known_store, postgres, tmp_path):
    """The JSON objects PostgreSQL builds for `trial ls` (store/listing.py), a deleted file's status included."""
    copy = tmp_path / "store"
    subprocess.run(["cp", "-a", str(known_store), str(copy)], check=True)
    url = postgres.new_database()
    with Store.open(copy, index_url=url) as store:
        store.reindex()
        gone = store.trials()[3].id
        store.trial_file(gone).unlink()
        expected = [t.model_dump(mode="json") for t in store.trials()]
        failures = [t.model_dump(mode="json") for t in store.trials(task="needle_lift", outcome="failure")]
    listed = _sufia("trial", "ls", "--store", str(copy), "--format", "json", env={"SUFIA_INDEX_URL": url})
    assert listed.returncode == 0, listed.stderr
    assert json.loads(listed.stdout)["trials"] == expected and expected[3]["status"] == "missing"
    # Both databases print the text stored when each trial was indexed: the same bytes.
    assert listed.stdout == _sufia("trial", "ls", "--store", str(copy), "--format", "json").stdout
    filtered = _sufia("trial", "ls", "--store", str(copy), "--task", "needle_lift", "--outcome", "failure", "--format", "json",
                      env={"SUFIA_INDEX_URL": url})
    assert json.loads(filtered.stdout)["trials"] == failures and failures

WRITER = textwrap.dedent("""
    import sys
    from sufia.store.store import Store
    from sufia.store.synthetic import StreamConfig, record_trial
    store = Store.open(sys.argv[1], create=True, index_url=sys.argv[3])
    for i in range(int(sys.argv[2])):
        record_trial(store, None, StreamConfig(duration_s=0.3, frame_rate_hz=4.0, resolution=64), seed=i)
    store.close()
""")


def test_four_processes_writing_one_postgres_index_lose_no_trial(tmp_path, postgres):
    url, path, per_process = postgres.new_database(), tmp_path / "store", 4
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(per_process), url], stderr=subprocess.PIPE)
             for _ in range(4)]
    for proc in procs:
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, err.decode()
    with Store.open(path, index_url=url) as store:
        trials = store.trials()
        assert len({t.id for t in trials}) == 4 * per_process and all(t.status == "complete" for t in trials)
        assert sorted(p.stem for p in store.trials_dir.glob("*.mcap")) == sorted(t.id for t in trials)
        assert not (path / "index.sqlite").exists()  # nothing went to a SQLite file


def test_sweep_records_into_postgres_and_resumes_from_it(tmp_path, postgres):
    url = postgres.new_database()
    (tmp_path / "two.toml").write_text('[sweep]\nname = "pg"\ntasks = ["needle_lift"]\nseeds = [0, 1]\n')
    args = ("sweep", "run", str(tmp_path / "two.toml"), "--store", str(tmp_path / "store"), "--index", url, "--format", "json")
    first = _sufia(*args, "--workers", "2")
    assert first.returncode == 0, first.stderr
    assert json.loads(first.stdout)["ran"] == 2
    again = _sufia(*args)
    assert again.returncode == 0 and json.loads(again.stdout)["skipped"] == 2
    with Store.open(tmp_path / "store", index_url=url) as store:
        (sweep,) = store.index.sweeps()
        assert sweep["cells"] == 2 and len(store.index.sweep_cells(sweep["id"])) == 2
    assert not (tmp_path / "store" / "index.sqlite").exists()
