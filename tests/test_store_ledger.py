"""The store ledger holds together under concurrent writers (real processes) and checks itself."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from sufia.store.ledger import GENESIS, Ledger
from sufia.store.store import Store
from sufia.store.verification import verify_store

WRITER = textwrap.dedent("""
    import sys
    from sufia.store.ledger import Ledger
    ledger = Ledger(sys.argv[1])
    for i in range(int(sys.argv[3])):
        ledger.append({"kind": "trial", "trial_id": f"{sys.argv[2]}-{i}", "file_sha256": "0" * 64})
""")

RECORDER = textwrap.dedent("""
    import sys
    from sufia.store.store import Store
    from sufia.store.synthetic import StreamConfig, record_trial
    store = Store.open(sys.argv[1], create=True)
    for i in range(int(sys.argv[3])):
        record_trial(store, f"{sys.argv[2]}-{i}", StreamConfig(duration_s=0.2, frame_rate_hz=5.0, resolution=32))
""")


def run_concurrently(script: str, path, writers: int, each: int) -> None:
    processes = [subprocess.Popen([sys.executable, "-c", script, str(path), f"w{n}", str(each)]) for n in range(writers)]
    assert [p.wait(timeout=300) for p in processes] == [0] * writers


def test_four_processes_appending_at_once_lose_nothing(tmp_path):
    run_concurrently(WRITER, tmp_path, writers=4, each=25)
    state = Ledger(tmp_path).read()
    assert state.ok, state.problems
    assert [e["seq"] for e in state.entries] == list(range(100))
    assert sorted(e["trial_id"] for e in state.entries) == sorted(f"w{n}-{i}" for n in range(4) for i in range(25))
    assert state.entries[0]["prev"] == GENESIS
    assert all(e["prev"] == p["entry_sha256"] for p, e in zip(state.entries, state.entries[1:]))


def test_recorders_finishing_at_once_each_get_an_entry_that_verifies(tmp_path):
    Store.open(tmp_path / "store", create=True).close()
    run_concurrently(RECORDER, tmp_path / "store", writers=3, each=4)
    with Store.open(tmp_path / "store") as store:
        result = verify_store(store)
    assert result.ledger["ok"] and result.ledger["entries"] == 12
    assert len(result.trials) == 12 and all(t.ok for t in result.trials.values()), result.as_dict()


def test_a_torn_last_line_is_reported_and_the_next_append_starts_a_fresh_line(tmp_path):
    ledger = Ledger(tmp_path)
    ledger.append({"kind": "trial", "trial_id": "a"})
    with open(ledger.path, "ab") as f:
        f.write(b'{"seq": 1, "kind": "tri')  # a write cut short by a crash
    written = ledger.append({"kind": "trial", "trial_id": "b"})
    assert written["seq"] == 1
    state = ledger.read()
    assert [e.get("trial_id") for e in state.entries] == ["a", "b"]
    assert len(state.problems) == 1 and state.problems[0].startswith("line 2: not JSON"), state.problems


def test_ledger_entry_names_what_the_recorder_wrote(tmp_path):
    from sufia.store.recorder import file_sha256
    from sufia.store.synthetic import SCENE_XML, StreamConfig, record_trial

    with Store.open(tmp_path / "store", create=True) as store:
        summary, _ = record_trial(store, "t", StreamConfig(duration_s=0.2, frame_rate_hz=5.0, resolution=32))
        (entry,) = store.ledger.read().entries
        trial = store.read_trial("t")
    assert entry["trial_id"] == "t" and entry["file"] == "trials/t.mcap"
    assert entry["file_sha256"] == file_sha256(tmp_path / "store" / "trials" / "t.mcap") == summary.file_sha256
    assert entry["chain_head"] == trial.chain_head == store.index_row("t")["chain_head"]
    assert entry["message_count"] == trial.message_count
    import hashlib

    assert entry["attachments"]["scene.xml"] == hashlib.sha256(SCENE_XML).hexdigest()
    assert json.loads(trial.metadata["sufia.integrity"]["attachments"]) == entry["attachments"]


def test_a_hundred_byte_flips_are_all_caught_after_a_reindex(tmp_path):
    """Flips anywhere (chunks, message index, summary, schemas, attachments, footer) survive no reindex."""
    import random
    import shutil

    from sufia.store.synthetic import StreamConfig, record_trial

    pristine = tmp_path / "pristine"
    with Store.open(pristine, create=True) as store:
        record_trial(store, "t", StreamConfig(duration_s=0.3, frame_rate_hz=4.0, resolution=32))
    size = (pristine / "trials" / "t.mcap").stat().st_size
    rng = random.Random(7)
    caught = []
    for n, offset in enumerate(sorted(rng.sample(range(size), 100))):
        copy = tmp_path / f"flip{n}"
        shutil.copytree(pristine, copy)
        path = copy / "trials" / "t.mcap"
        data = bytearray(path.read_bytes())
        data[offset] ^= 1 << rng.randrange(8)
        path.write_bytes(bytes(data))
        with Store.open(copy) as store:
            store.reindex()
            report = verify_store(store).trials["t"]
        caught.append(not report.ok and any(d.what in ("ledger.file_sha256", "file") for d in report.differences))
        shutil.rmtree(copy)
    assert sum(caught) == 100, [i for i, c in enumerate(caught) if not c]


def test_a_file_whose_name_cannot_be_a_trial_id_is_reported(tmp_path):
    import shutil

    from sufia.store.synthetic import StreamConfig, record_trial

    with Store.open(tmp_path / "store", create=True) as store:
        record_trial(store, "t", StreamConfig(duration_s=0.2, frame_rate_hz=5.0, resolution=32))
        shutil.copy(store.trials_dir / "t.mcap", store.trials_dir / "no good.mcap")
        result = verify_store(store)
    assert result.trials["t"].ok
    bad = result.trials["no good"]
    assert not bad.ok and bad.differences[0].what == "file_name"
