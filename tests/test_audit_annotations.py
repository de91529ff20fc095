"""Reviewer annotations: append-only, superseded never erased, hash-chained so edits show."""

import json
import multiprocessing

import pytest

from sufia.errors import UsageError
from sufia.reports.annotations import AnnotationLog, AnnotationTampered, genesis_hash


def test_entries_append_and_supersede(tmp_path):
    log = AnnotationLog(tmp_path)
    first = log.append("trial-1", "dr-a", "execution", "needle slipped")
    second = log.append("trial-1", "dr-b", "planning", "grasp pose was wrong")
    entries = log.entries("trial-1")
    assert [e.verdict for e in entries] == ["execution", "planning"]
    assert entries[0] == first  # the earlier entry is kept exactly as written
    assert second.prev_sha256 == first.sha256 and first.prev_sha256 == genesis_hash("trial-1")
    assert log.latest("trial-1").reviewer == "dr-b"
    assert set(log.latest_by_trial()) == {"trial-1"}
    assert log.entries("never-annotated") == []
    lines = (tmp_path / "annotations" / "trial-1.jsonl").read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["reason"] == "needle slipped"


@pytest.mark.parametrize("tamper,message", [
    ("edit", "edited after it was written"),
    ("delete_first", "does not follow"),
    ("swap", "out of place"),
    ("garbage", "not a valid annotation"),
])
def test_tampering_is_evident(tmp_path, tamper, message):
    log = AnnotationLog(tmp_path)
    for verdict in ("execution", "planning", "confirmed"):
        log.append("t", "dr-a", verdict, f"because {verdict}")
    path = log.path("t")
    lines = path.read_text().splitlines()
    if tamper == "edit":
        lines[1] = lines[1].replace("because planning", "because execution")
    elif tamper == "delete_first":
        lines = [json.dumps({**json.loads(line), "seq": i}) for i, line in enumerate(lines[1:])]
    elif tamper == "swap":
        lines[0], lines[1] = lines[1], lines[0]
    else:
        lines.append("{not json")
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(AnnotationTampered, match=message) as caught:
        log.entries("t")
    assert str(path) in str(caught.value)
    with pytest.raises(AnnotationTampered):  # nothing can be appended on top of a broken chain either
        log.append("t", "dr-c", "planning", "more")


def test_bad_annotations_are_refused_with_the_value(tmp_path):
    log = AnnotationLog(tmp_path)
    with pytest.raises(UsageError, match="'maybe'"):
        log.append("t", "dr-a", "maybe", "x")
    with pytest.raises(UsageError, match="reviewer"):
        log.append("t", " ", "planning", "x")
    with pytest.raises(UsageError, match="../etc"):
        log.append("../etc", "dr-a", "planning", "x")
    assert not (tmp_path / "annotations" / "t.jsonl").exists()


def _append_many(args):
    path, reviewer = args
    log = AnnotationLog(path)
    for i in range(15):
        log.append("shared", reviewer, "planning", f"{reviewer} {i}")


def test_concurrent_reviewers_keep_one_chain(tmp_path):
    with multiprocessing.get_context("spawn").Pool(3) as pool:
        pool.map(_append_many, [(tmp_path, f"dr-{i}") for i in range(3)])
    entries = AnnotationLog(tmp_path).entries("shared")  # verifies the chain
    assert len(entries) == 45 and [e.seq for e in entries] == list(range(45))


@pytest.mark.parametrize("trial_id", ["..", ".hidden", "-rf", "a/b", "x" * 129, ""])
def test_annotations_accept_exactly_the_trial_ids_a_store_accepts(tmp_path, trial_id):
    from sufia.store.store import Store

    with Store.open(tmp_path / "store", create=True) as store, pytest.raises(UsageError, match="invalid trial id"):
        store.trial_file(trial_id)
    log = AnnotationLog(tmp_path)
    with pytest.raises(UsageError, match="invalid trial id"):
        log.append(trial_id, "dr-a", "execution", "needle slipped")
    assert not (tmp_path / "annotations").exists() or not any((tmp_path / "annotations").iterdir())
