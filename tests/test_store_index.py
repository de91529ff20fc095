"""The SQLite index: rebuilt from files equals live, concurrent writers, crash recovery, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from sufia.errors import UnknownName
from sufia.records import ArmState, Event
from sufia.store.errors import CorruptTrialFile, StoreError, TrialNotFound
from sufia.store.store import INDEX_FILE, Store
from sufia.store.synthetic import SCENE_XML, StreamConfig, make_header, record_stream, record_trial

SMALL = StreamConfig(duration_s=0.6, frame_rate_hz=2.0, resolution=64)


def delete_index(store_path):
    for suffix in ("", "-wal", "-shm"):
        path = store_path / (INDEX_FILE + suffix)
        if path.exists():
            path.unlink()


def test_reindex_from_files_alone_equals_the_live_index(tmp_path):
    path = tmp_path / "store"
    with Store.open(path, create=True) as store:
        record_trial(store, "t-success", SMALL, seed=1)
        record_trial(store, "t-failure", SMALL, seed=2, success=False, model="gpt-4-turbo")
        record_trial(store, "t-replay", SMALL, seed=1, parent_trial_id="t-success", changes={"model": "gpt-4-turbo"})
        with pytest.raises(KeyboardInterrupt):
            with store.recorder(make_header("t-interrupted"), {"scene.xml": SCENE_XML}) as rec:
                for record in record_stream(SMALL):
                    rec.emit(record)
                raise KeyboardInterrupt
        live = store.index.dump()
    assert len(live["trials"]) == 4 and len(live["api_calls"]) == 4 * 8 and live["events"]
    delete_index(path)
    with Store.open(path) as store:
        assert store.trials() == []
        report = store.reindex()
        assert sorted(report.indexed) == ["t-failure", "t-interrupted", "t-replay", "t-success"]
        assert store.index.dump() == live
        assert store.get("t-replay").parent_id == "t-success"
        assert store.get("t-interrupted").outcome == "interrupted"


def test_filters_select_trials(tmp_path):
    with Store.open(tmp_path / "store", create=True) as store:
        record_trial(store, "a", SMALL, task="needle_lift")
        record_trial(store, "b", SMALL, task="needle_handover", success=False)
        record_trial(store, "c", SMALL, task="needle_lift", model="mixtral", variant="N3")
        assert [t.id for t in store.trials(task="needle_lift")] == ["a", "c"]
        assert [t.id for t in store.trials(outcome="failure")] == ["b"]
        assert [t.id for t in store.trials(model="mixtral", variant="N3")] == ["c"]
        assert [t.id for t in store.trials(where={"seed": 0, "success": True})] == ["a", "c"]
        with pytest.raises(UnknownName, match="colour"):
            store.trials(where={"colour": "red"})


WRITER = textwrap.dedent("""
    import sys
    from sufia.store.store import Store
    from sufia.store.synthetic import StreamConfig, record_trial
    store = Store.open(sys.argv[1], create=True)
    for i in range(int(sys.argv[2])):
        record_trial(store, None, StreamConfig(duration_s=0.3, frame_rate_hz=4.0, resolution=64), seed=i)
    store.close()
""")


def test_four_processes_writing_one_store_lose_no_trial(tmp_path):
    path = tmp_path / "store"
    per_process = 5
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(per_process)], stderr=subprocess.PIPE)
             for _ in range(4)]
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err.decode()
    with Store.open(path) as store:
        trials = store.trials()
        assert len(trials) == 4 * per_process and len({t.id for t in trials}) == 4 * per_process
        assert all(t.status == "complete" and t.outcome == "success" for t in trials)
        assert sorted(p.stem for p in store.trials_dir.glob("*.mcap")) == sorted(t.id for t in trials)
        live = store.index.dump()
    delete_index(path)
    with Store.open(path) as store:
        store.reindex()
        assert store.index.dump() == live


KILLED = textwrap.dedent("""
    import sys, time
    from sufia.records import Event
    from sufia.store.store import Store
    from sufia.store.synthetic import StreamConfig, make_header, record_stream, SCENE_XML
    store = Store.open(sys.argv[1], create=True)
    with store.recorder(make_header("killed"), {"scene.xml": SCENE_XML}) as rec:
        for n, record in enumerate(record_stream(StreamConfig(duration_s=60.0, frame_rate_hz=5.0))):
            rec.emit(record)
            if n == 2000:
                rec.emit(Event(sim_time_s=record.sim_time_s if hasattr(record, 'sim_time_s') else 0.0,
                               event="note", message="checkpoint"))  # events flush
                print("ready", flush=True)
            if n > 2000:
                time.sleep(0.001)
""")


def test_sigkilled_trial_is_recovered_as_incomplete(tmp_path):
    path = tmp_path / "store"
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().strip() == b"ready", proc.stderr.read().decode()
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    with Store.open(path) as store:
        before = store.get("killed")
        assert before.status == "incomplete" and before.outcome == "incomplete"  # what the live index knew
        report = store.reindex()
        assert report.incomplete == ["killed"] and report.corrupt == {}
        trial = store.read_trial("killed")
        assert not trial.complete and trial.outcome is None
        arm_states = trial.records_of(ArmState)
        assert len(arm_states) >= 600  # everything emitted before the flushed "checkpoint" event
        assert any(e.message == "checkpoint" for e in trial.records_of(Event))
        row = store.get("killed")
        assert row.status == "incomplete" and row.outcome == "incomplete" and row.success is None
        assert row.sim_time_s > 5.0 and row.planning_steps == 0
        with pytest.raises(CorruptTrialFile, match="killed.mcap"):
            store.read_trial("killed", require_complete=True)
        from sufia.store.bags import export_trial

        exported = export_trial(store, "killed", "rosbag2", tmp_path / "killed_bag")  # what it holds still exports
        assert exported.topics["/PSM1/measured_js"] == sum(1 for a in arm_states if a.arm == "PSM1")


def test_missing_file_is_reported_as_missing(tmp_path):
    with Store.open(tmp_path / "store", create=True) as store:
        summary, _ = record_trial(store, "gone", SMALL)
        (store.path / summary.file).unlink()
        assert store.get("gone").status == "missing"
        assert [t.status for t in store.trials()] == ["missing"]
        assert store.reindex().missing == ["gone"]
        assert store.get("gone").status == "missing"
        with pytest.raises(CorruptTrialFile, match="gone.mcap.*missing"):
            store.read_trial("gone")


def test_bad_input_gets_errors_naming_it(tmp_path):
    (tmp_path / "notastore").mkdir()
    (tmp_path / "notastore" / "thesis.pdf").write_bytes(b"%PDF")
    with pytest.raises(StoreError, match="notastore.*not a sufia store"):
        Store.open(tmp_path / "notastore")
    with pytest.raises(StoreError, match="notastore.*not empty"):
        Store.open(tmp_path / "notastore", create=True)
    with pytest.raises(StoreError, match="nowhere.*does not exist"):
        Store.open(tmp_path / "nowhere")
    with Store.open(tmp_path / "store", create=True) as store:
        with pytest.raises(TrialNotFound, match="no-such-trial"):
            store.get("no-such-trial")
        with pytest.raises(TrialNotFound, match="no-such-trial"):
            store.read_trial("no-such-trial")
        summary, _ = record_trial(store, "bad", SMALL)
        path = store.path / summary.file
        data = bytearray(path.read_bytes())
        middle = len(data) // 2
        data[middle: middle + 64] = bytes(64)  # zero a block inside a compressed chunk
        path.write_bytes(bytes(data))
        with pytest.raises(CorruptTrialFile, match="bad.mcap"):
            store.read_trial("bad")
        path.write_bytes(bytes(data[:40]))  # cut before the first chunk ends
        with pytest.raises(CorruptTrialFile, match="bad.mcap"):
            store.read_trial("bad")
        assert store.reindex().corrupt.keys() == {"bad.mcap"}


def test_a_file_cut_short_reads_back_up_to_the_cut(tmp_path):
    config = StreamConfig(duration_s=2.0, frame_rate_hz=2.0)
    with Store.open(tmp_path / "store", create=True) as store:
        summary, emitted = record_trial(store, "cut", config)
        path = store.path / summary.file
        data = path.read_bytes()
        path.write_bytes(data[: int(len(data) * 0.6)])
        trial = store.read_trial("cut")
        assert not trial.complete and "partial record" in trial.problem
        n_arm = sum(isinstance(r, ArmState) for r in emitted)
        assert 0 < len(trial.records_of(ArmState)) < n_arm
        assert store.reindex().incomplete == ["cut"]


def test_index_of_another_schema_version_is_rebuilt_on_open(tmp_path):
    import sqlite3

    path = tmp_path / "store"
    with Store.open(path, create=True) as store:
        record_trial(store, "kept", SMALL)
        live = store.index.dump()
    with sqlite3.connect(path / INDEX_FILE) as db:
        db.execute("PRAGMA user_version=99")
        db.execute("DELETE FROM events")
    with Store.open(path) as store:
        assert store.index.rebuilt
        assert store.index.dump() == live


def test_llm_request_without_response_and_api_call_without_result_index_and_reindex(tmp_path):
    """An interrupted LLM call or API call leaves rows with missing fields; live and rebuilt agree."""
    from sufia.records import ApiCall, ChatMessage, LLMRequest

    path = tmp_path / "store"
    with Store.open(path, create=True) as store:
        with pytest.raises(KeyboardInterrupt), store.recorder(make_header("half"), {"scene.xml": SCENE_XML}) as rec:
            rec.emit(LLMRequest(sim_time_s=0.0, call_index=0, model_id="m", request_sha256="0" * 64,
                                messages=[ChatMessage(role="user", content="lift")]))
            for record in record_stream(SMALL):
                rec.emit(record)
            rec.emit(LLMRequest(sim_time_s=0.6, call_index=9, model_id="m", request_sha256="1" * 64,
                                messages=[ChatMessage(role="user", content="again")]))
            rec.emit(ApiCall(sim_time_s=0.6, call_id=99, block_index=0, function="close_gripper", arguments={}))
            raise KeyboardInterrupt
        timeline = store.index_children("half")
        assert timeline["llm_calls"][-1]["call_index"] == 9 and timeline["llm_calls"][-1]["finish_reason"] is None
        assert timeline["api_calls"][-1]["call_id"] == 99 and timeline["api_calls"][-1]["result"] is None
        live = store.index.dump()
    delete_index(path)
    with Store.open(path) as store:
        store.reindex()
        assert store.index.dump() == live


def test_unversioned_index_of_an_older_layout_is_rebuilt_on_open(tmp_path):
    import sqlite3

    path = tmp_path / "store"
    with Store.open(path, create=True) as store:
        record_trial(store, "old", SMALL)
        live = store.index.dump()
    with sqlite3.connect(path / INDEX_FILE) as db:  # what an index from before the header columns looked like
        db.execute("PRAGMA user_version=0")
        db.execute("ALTER TABLE trials DROP COLUMN checker")
    with Store.open(path) as store:
        assert store.index.rebuilt and store.index.dump() == live


def test_index_of_schema_3_gets_its_configurations_by_a_rebuild(tmp_path):
    """An index from before the configurations table (schema 3) is rebuilt once from the files, and reports count it."""
    import sqlite3

    from sufia.reports.report import report_from_store

    path = tmp_path / "store"
    with Store.open(path, create=True) as store:
        record_trial(store, "old", SMALL)
        live = store.index.dump()
        table = report_from_store(store).tables[0]
    with sqlite3.connect(path / INDEX_FILE) as db:  # what schema 3 had: no configuration key, no configurations table
        db.execute("DROP TABLE configurations")
        db.execute("ALTER TABLE trials DROP COLUMN configuration_key")
        db.execute("PRAGMA user_version=3")
    with Store.open(path) as store:
        assert store.index.rebuilt and store.index.dump() == live
        assert report_from_store(store).tables[0].rows == table.rows and len(table.rows) == 1
    with Store.open(path) as store:
        assert not store.index.rebuilt  # once
    with sqlite3.connect(path / INDEX_FILE) as db:
        assert db.execute("SELECT count(*) FROM configurations").fetchone()[0] == 1
