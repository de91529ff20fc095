"""Exact replay reads the recorded file once and compares sensor records as bytes, decoding only
where they differ: it holds what the store's reader holds (new and 0.1.0 files alike), reports an
edited arm state or object pose at that record and field, and leaves files it does not read as it
expects (cut short, damaged) to the store's reader, as before."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
from trial_helpers import open_store, rewrite_trial

from sufia.records import ArmState, FrameRecord, ObjectPoses
from sufia.replay.compare import ReplayComparator, comparable, encodes_as, first_field_difference
from sufia.replay.file_scan import scan
from sufia.replay.recording import (
    LazyRecord,
    _in_turn,
    _read_items,
    decoded,
    read_complete_file,
    read_recording,
)
from sufia.replay.runner import replay_trial
from sufia.runner import TrialSpec, run_trial
from sufia.store.errors import CorruptTrialFile
from sufia.store.reader import RawMessage, iter_raw, read_trial_file

LEGACY_FILES = sorted((Path(__file__).resolve().parent.parent / "fixtures" / "trials").glob("*/trials/*.mcap"))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A store with one reference needle handover (two arms, frames, object poses)."""
    store = open_store(tmp_path_factory.mktemp("recording"))
    return store, run_trial(TrialSpec(task="needle_handover", seed=3), store).id


def _same(a, b) -> bool:
    if type(a) is not type(b):
        return False
    if hasattr(a, "model_dump"):
        return a == b
    return first_field_difference(comparable(a), comparable(b)) is None


def _as_tuple(item):
    if isinstance(item, RawMessage):
        return dataclasses.astuple(item)
    return type(item).__name__, getattr(item, "name", None), bytes(getattr(item, "data", b"")), getattr(item, "metadata", None)


def test_the_recording_holds_what_the_store_reader_reads(recorded):
    store, trial_id = recorded
    recording = read_recording(store, trial_id)
    assert set(recording.columns) == {"arm_state/PSM1", "arm_state/PSM2", "object_poses"}
    lazy = [r for r in recording.records if isinstance(r, LazyRecord)]
    assert len(lazy) > 1000  # the sensor records were kept as bytes, not decoded
    full = store.read_trial(trial_id)
    assert recording.header == full.header and recording.attachments == full.attachments
    assert len(recording.records) == len(full.records)
    assert all(_same(decoded(a), b) for a, b in zip(recording.records, full.records))


@pytest.mark.parametrize("path", LEGACY_FILES, ids=lambda p: p.stem)
def test_files_of_0_1_0_read_as_the_store_reader_reads_them(path):
    recording = read_complete_file(path)
    full = read_trial_file(path)
    assert recording is not None and recording.header == full.header
    assert len(recording.records) == len(full.records)
    assert all(_same(decoded(a), b) for a, b in zip(recording.records, full.records))


def _messages_of(entry):
    return entry.stream, [dataclasses.astuple(m) for m in entry.messages]


@pytest.mark.parametrize("path", [*LEGACY_FILES, None], ids=lambda p: p.stem if p else "fresh")
def test_state_rate_columns_group_the_records_as_reading_message_by_message_does(path, recorded):
    """Arm states and object poses are cut out into one column per part and grouped by index: the same
    records, in the same place in the file's order, as grouping the file's messages one by one."""
    if path is None:
        store, trial_id = recorded
        path = store.trial_file(trial_id)
    by_columns = read_complete_file(path)
    one_by_one = _read_items(list(enumerate(scan(path, viewer=False))))
    assert by_columns is not None and one_by_one is not None and by_columns.columns and not one_by_one.columns
    assert len(by_columns.records) == len(one_by_one.records)
    for a, b in zip(by_columns.records, one_by_one.records):
        if isinstance(b, LazyRecord):
            assert isinstance(a, LazyRecord) and _messages_of(a) == _messages_of(b)
        else:
            assert a == b


def test_columns_out_of_turn_are_not_grouped_by_index():
    js, cp, jaw = [(0, 0, b"")], [(1, 0, b"")], [(2, 0, b"")]
    assert _in_turn((js, cp, jaw))
    assert not _in_turn((cp, js, jaw))  # a record's parts out of order
    assert not _in_turn((js + [(3, 0, b"")], cp, jaw))  # a part without the others
    assert not _in_turn(([(0, 0, b""), (4, 0, b"")], [(1, 0, b""), (3, 0, b"")], [(2, 0, b""), (5, 0, b"")]))


def test_a_frame_is_compared_as_bytes_whatever_its_wall_time(recorded):
    """A replayed frame's CameraMeta holds the replay's own wall time: the frame still compares as its
    recorded bytes, undecoded; any other field of it that differs is found field by field."""
    store, trial_id = recorded
    recording = read_recording(store, trial_id)
    lazy = next(r for r in recording.records if isinstance(r, LazyRecord) and r.stream == "camera_frame")
    frame = read_recording(store, trial_id).records[recording.records.index(lazy)].record
    assert isinstance(frame, FrameRecord)
    later = dataclasses.replace(frame, meta=frame.meta.model_copy(update={"wall_time_s": frame.meta.wall_time_s + 1.5}))
    assert encodes_as(later, lazy) and "record" not in vars(lazy)  # not decoded
    other_query = dataclasses.replace(later, meta=later.meta.model_copy(update={"query": "tissue"}))
    assert not encodes_as(other_query, lazy)
    comparator = ReplayComparator([lazy])
    comparator.emit(other_query)
    d = comparator.divergence
    assert d is not None and (d.stream, d.index, d.field, d.replayed) == ("camera_frame", 0, "query", "tissue")


@pytest.mark.parametrize("path", LEGACY_FILES[:2], ids=lambda p: p.stem)
def test_the_scan_yields_what_iter_raw_yields(path, recorded):
    store, trial_id = recorded
    for file in (path, store.trial_file(trial_id)):
        with open(file, "rb") as stream:
            assert [_as_tuple(i) for i in scan(file)] == [_as_tuple(i) for i in iter_raw(stream)]


def _edit_nth(cls, n: int, change):
    seen = {"count": 0}

    def edit(_index, record):
        if isinstance(record, cls):
            seen["count"] += 1
            if seen["count"] == n + 1:
                return change(record)
        return record

    return edit


def test_an_edited_arm_state_is_reported_at_that_state_and_field(recorded):
    store, trial_id = recorded
    psm2 = _edit_nth(ArmState, 2 * 40 + 1, lambda r: dataclasses.replace(r, jaw_angle=r.jaw_angle + 1e-12))
    report = replay_trial(store, rewrite_trial(store, trial_id, psm2))  # PSM1 and PSM2 alternate
    d = report.divergence
    assert (d.stream, d.index, d.field) == ("arm_state/PSM2", 40, "jaw_angle")
    assert d.recorded == d.replayed + 1e-12


def test_an_edited_object_pose_is_reported_at_that_pose(recorded):
    store, trial_id = recorded

    def move_needle(record):
        position, quaternion = record.poses["needle"]
        return dataclasses.replace(record, poses={**record.poses, "needle": (position + [0, 0, 1e-9], quaternion)})

    report = replay_trial(store, rewrite_trial(store, trial_id, _edit_nth(ObjectPoses, 77, move_needle)))
    d = report.divergence
    assert (d.stream, d.index, d.field) == ("object_poses", 77, "poses.needle.position")


def test_a_cut_short_file_is_read_by_the_store_reader_and_diverges_where_it_ends(recorded):
    store, trial_id = recorded
    copy = rewrite_trial(store, trial_id, lambda _i, record: record)
    path = store.trial_file(copy)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    full = store.read_trial(copy)
    assert not full.complete
    recording = read_recording(store, copy)
    assert not any(isinstance(r, LazyRecord) for r in recording.records)
    assert len(recording.records) == len(full.records)
    assert all(_same(a, b) for a, b in zip(recording.records, full.records))
    d = replay_trial(store, copy).divergence
    assert d is not None and (d.field, d.recorded, d.replayed) == ("<record>", "<absent>", "present")


def test_a_damaged_file_is_refused_as_the_store_reader_refuses_it(recorded):
    store, trial_id = recorded
    copy = rewrite_trial(store, trial_id, lambda _i, record: record)
    path = store.trial_file(copy)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptTrialFile) as from_reader:
        store.read_trial(copy)
    with pytest.raises(CorruptTrialFile) as from_replay:
        replay_trial(store, copy)
    assert str(from_replay.value) == str(from_reader.value)


def test_a_file_named_after_another_trial_is_refused(recorded):
    store, trial_id = recorded
    other = rewrite_trial(store, trial_id, lambda _i, record: record)
    shutil.copyfile(store.trial_file(trial_id), store.trial_file(other))  # the file of trial_id under other's name
    with pytest.raises(CorruptTrialFile, match="renamed or swapped"):
        replay_trial(store, other)


def _video_frames(path):
    """The video messages of a trial file: (sim time in ns, frame id, format, JPEG bytes)."""
    from sufia.store.codecs import TYPESTORE
    from sufia.store.video import COMPRESSED_IMAGE

    recording = read_complete_file(path)
    assert recording is not None
    frames = []
    for log_time, data in recording.video:
        message = TYPESTORE.deserialize_cdr(data, COMPRESSED_IMAGE)
        stamp = message.header.stamp
        assert stamp.sec * 1_000_000_000 + stamp.nanosec == log_time
        frames.append((log_time - recording.epoch_ns, message.header.frame_id, message.format, bytes(message.data)))
    return frames


def test_an_identical_replay_writes_the_recorded_video_again_on_its_own_clock(recorded):
    store, trial_id = recorded
    report = replay_trial(store, trial_id)
    assert report.identical
    original, replayed = _video_frames(store.trial_file(trial_id)), _video_frames(store.trial_file(report.replay_id))
    assert len(original) >= 5 and replayed == original


def test_recorded_video_is_served_while_the_replay_is_identical_at_the_frame_s_time_and_camera(recorded):
    from sufia.replay.recorded import RequestDivergence
    from sufia.replay.recorded_video import RecordedVideo
    from sufia.store.ros_channels import camera_name_of

    store, trial_id = recorded
    recording = read_recording(store, trial_id)
    frames = _video_frames(store.trial_file(trial_id))
    comparator = ReplayComparator(recording)
    video = RecordedVideo(recording.video, recording.epoch_ns, comparator)
    sim_ns, frame_id, _, jpeg = frames[1]
    camera = camera_name_of(frame_id)
    assert video(1, sim_ns / 1e9, camera) == jpeg
    assert video(1, sim_ns / 1e9 + 1e-3, camera) is None  # not the moment it was recorded at
    assert video(1, sim_ns / 1e9, "other_camera") is None
    assert video(len(frames), sim_ns / 1e9, camera) is None  # more frames than were recorded
    comparator.note_llm_divergence(RequestDivergence(0, None, "recorded", "replayed"))
    assert video(1, sim_ns / 1e9, camera) is None  # diverged: the replay renders its own
