"""A trial recorded through the real recorder reads back, with mcap's own reader and with ours."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader

from sufia.records import (
    ApiResult,
    ArmState,
    Event,
    FrameRecord,
    LLMResponse,
    ObjectPoses,
    SimCheckpoint,
    Topic,
    TrialHeader,
    TrialOutcome,
)
from sufia.store.errors import RecorderError, TrialExists
from sufia.store.store import Store
from sufia.store.synthetic import SCENE_XML, StreamConfig, make_header, make_outcome, record_stream, record_trial


@pytest.fixture()
def store(tmp_path):
    with Store.open(tmp_path / "store", create=True) as s:
        yield s


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One realistic trial: 3 s at 50 Hz, two arms, 512x512 frames."""
    store = Store.open(tmp_path_factory.mktemp("rec") / "store", create=True)
    summary, emitted = record_trial(store, "trial-a", StreamConfig(duration_s=3.0))
    yield store, summary, emitted
    store.close()


ROSOUT_RECORDS = ("LLMRequest", "LLMResponse", "CodeBlock", "ApiCall", "ApiResult", "Event", "TrialOutcome")


def expected_topic_counts(emitted):
    """Record channels, plus the viewer channels: one /rosout line per story record (and the outcome),
    one /tf_static per distinct camera pose, one MarkerArray per ObjectPoses."""
    counts = Counter({Topic.TRIAL: 1, Topic.OUTCOME: 1, "/rosout": 1})
    poses = set()
    for r in emitted:
        if type(r).__name__ in ROSOUT_RECORDS:
            counts["/rosout"] += 1
        if isinstance(r, FrameRecord) and np.asarray(r.meta.world_from_camera).tobytes() not in poses:
            poses.add(np.asarray(r.meta.world_from_camera).tobytes())
            counts["/tf_static"] += 1
        if isinstance(r, ArmState):
            for topic in (Topic.measured_js(r.arm), Topic.measured_cp(r.arm), Topic.jaw_measured_js(r.arm)):
                counts[topic] += 1
        elif isinstance(r, FrameRecord):
            for topic in (Topic.COLOR, Topic.DEPTH, Topic.SEGMENTATION, Topic.CAMERA_INFO, Topic.CAMERA_META):
                counts[topic] += 1
        elif isinstance(r, ObjectPoses):
            counts[Topic.TF] += 1
            counts["/scene/markers"] += 1  # the 3D scene at the state rate
        elif isinstance(r, SimCheckpoint):
            counts[Topic.SIM_STATE] += 1
        else:
            from sufia.records import JSON_TOPICS

            counts[JSON_TOPICS[type(r)]] += 1
    return counts


def test_mcap_reader_with_crc_validation_sees_every_record_kind(recorded):
    store, summary, emitted = recorded
    with open(store.path / summary.file, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        mcap_summary = reader.get_summary()
        seen = Counter()
        encodings = {}
        for schema, channel, _message in reader.iter_messages(log_time_order=False):
            seen[channel.topic] += 1
            encodings[channel.topic] = (schema.encoding, channel.message_encoding, schema.name)
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert seen == expected_topic_counts(emitted)
    assert seen["/PSM1/measured_js"] == 150 and seen[Topic.COLOR] == 2 + 2  # 2 perception queries + periodic at 1 s and 2 s
    assert encodings["/PSM1/measured_js"] == ("ros2msg", "cdr", "sensor_msgs/msg/JointState")
    assert encodings["/PSM1/measured_cp"][2] == "geometry_msgs/msg/PoseStamped"
    assert encodings[Topic.TF][2] == "tf2_msgs/msg/TFMessage"
    assert encodings[Topic.COLOR][2] == "sensor_msgs/msg/Image"
    assert encodings[Topic.CAMERA_INFO][2] == "sensor_msgs/msg/CameraInfo"
    assert encodings[Topic.LLM_REQUEST][:2] == ("jsonschema", "json")
    assert {c.compression for c in mcap_summary.chunk_indexes} == {"zstd"}
    assert attachments["scene.xml"] == SCENE_XML
    assert metadata["sufia.integrity"]["chain_head"] == store.index_row(summary.id)["chain_head"]
    assert int(metadata["sufia.integrity"]["message_count"]) == sum(seen.values())


def test_read_trial_gives_back_every_record_in_emission_order(recorded):
    store, summary, emitted = recorded
    trial = store.read_trial(summary.id)
    assert trial.complete and trial.problem is None
    assert trial.header.trial_id == "trial-a" and trial.attachments["scene.xml"] == SCENE_XML
    body = trial.records[1:-1]
    assert isinstance(trial.records[0], TrialHeader) and isinstance(trial.records[-1], TrialOutcome)
    assert [type(r) for r in body] == [type(r) for r in emitted]
    for got, sent in zip(body, emitted):
        if isinstance(sent, ArmState):
            assert got.arm == sent.arm and got.joint_names == sent.joint_names
            np.testing.assert_array_equal(got.positions, sent.positions)
            np.testing.assert_array_equal(got.velocities, sent.velocities)
            np.testing.assert_array_equal(got.tip_position, sent.tip_position)
            np.testing.assert_array_equal(got.tip_quaternion, sent.tip_quaternion)
            assert got.jaw_angle == sent.jaw_angle
            assert abs(got.sim_time_s - sent.sim_time_s) < 1e-9
        elif isinstance(sent, SimCheckpoint):
            assert got.state.tobytes() == sent.state.tobytes() and got.sim_time_s == sent.sim_time_s
            assert got.step == sent.step and got.sha256 == sent.sha256
        elif isinstance(sent, FrameRecord):
            for name in ("rgb", "depth", "segmentation"):
                a, b = getattr(got.frame, name), getattr(sent.frame, name)
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
            assert got.frame.intrinsics == sent.frame.intrinsics and got.frame.labels == sent.frame.labels
            np.testing.assert_array_equal(got.frame.world_from_camera, sent.frame.world_from_camera)
            assert got.meta == sent.meta
        elif isinstance(sent, ObjectPoses):
            assert got.poses.keys() == sent.poses.keys()
            for name, (pos, quat) in sent.poses.items():
                np.testing.assert_array_equal(got.poses[name][0], pos)
                np.testing.assert_array_equal(got.poses[name][1], quat)
        else:
            assert got == sent


def test_index_row_summarises_the_trial(recorded):
    store, summary, emitted = recorded
    row = store.get(summary.id)
    assert row == summary
    assert row.status == "complete" and row.outcome == "success" and row.success is True
    assert row.llm_calls == 2 and row.planning_steps == 8
    assert row.prompt_tokens == sum(r.usage.prompt_tokens for r in emitted if isinstance(r, LLMResponse))
    assert row.sim_time_s == pytest.approx(3.0) and row.file_sha256
    full = store.index_row(summary.id)
    assert full["header"]["scenario"] == {"needle_xy": [0.01, -0.02], "perturbations": []}
    assert full["checker"]["metrics"] == {"lift_mm": 25.0} and full["instruction"] == "Lift the needle."
    timeline = store.index_children(summary.id)
    assert [r["function"] for r in timeline["api_calls"]][:2] == ["detect_object", "move_gripper_to"]
    assert timeline["api_calls"][0]["printed"].startswith("needle 0")
    assert [r["event"] for r in timeline["events"]] == ["verify_ok", "grasp"]
    assert len(timeline["llm_calls"]) == 2 and timeline["llm_calls"][0]["finish_reason"] == "stop"


def test_same_records_give_bitwise_identical_files_whatever_the_pace(tmp_path):
    import time

    config = StreamConfig(duration_s=2.0, frame_rate_hz=2.0, resolution=64)
    records = list(record_stream(config, seed=7))
    files = []
    for name, pause_s in (("fast", 0.0), ("slow", 0.004)):  # the slow one takes > 1 s of wall time
        with Store.open(tmp_path / name, create=True) as store:
            with store.recorder(make_header("same-id"), {"scene.xml": SCENE_XML}) as rec:
                for record in records:
                    rec.emit(record)
                    time.sleep(pause_s)
                summary = rec.finish(make_outcome(records, config.duration_s))
            files.append((store.path / summary.file).read_bytes())
    assert files[0] == files[1]


def test_records_at_one_sim_time_keep_emission_order_and_time_never_goes_back(store):
    header = make_header("order")
    sent = [Event(sim_time_s=1.0, event="note", message=str(i)) for i in range(5)]
    sent.insert(3, Event(sim_time_s=0.5, event="note", message="late"))  # stamped earlier than its predecessor
    with store.recorder(header, {"scene.xml": SCENE_XML}) as rec:
        for record in sent:
            rec.emit(record)
        rec.finish(make_outcome([], 1.0))
    trial = store.read_trial("order")
    events = trial.records_of(Event)
    assert [e.message for e in events] == ["0", "1", "2", "late", "3", "4"]
    assert trial.log_times_ns == sorted(trial.log_times_ns)
    assert events[3].sim_time_s == 0.5  # the record itself is kept as emitted


def test_exception_inside_the_recorder_finishes_the_trial_as_interrupted(store):
    header = make_header("crashy")
    with pytest.raises(ZeroDivisionError), store.recorder(header, {"scene.xml": SCENE_XML}) as rec:
        for record in record_stream(StreamConfig(duration_s=0.4, frame_rate_hz=0, resolution=32)):
            rec.emit(record)
        1 / 0  # noqa: B018 - the error the recorder must record
    trial = store.read_trial("crashy", require_complete=True)
    assert trial.outcome.outcome == "interrupted" and "ZeroDivisionError" in trial.outcome.reason
    assert trial.records_of(Event)[-1].event == "interrupted"
    row = store.get("crashy")
    assert row.outcome == "interrupted" and row.success is False and row.status == "complete"
    assert len(trial.records_of(ArmState)) == 2 * 20  # 0.4 s at 50 Hz, two arms


def test_a_ctrl_c_raised_as_the_trial_file_is_made_leaves_it_listed_as_incomplete(store, monkeypatch):
    """A SIGINT that arrives while open() makes the file is raised as open returns (the interpreter checks
    for signals after each call): the file is there, with no handle to it. `trial ls` lists it (it once did
    not, in .ci/run, where the batch Ctrl-C test signals as the first file appears)."""
    import builtins

    import sufia.store.recorder as recorder_module

    def open_then_interrupted(path, mode="r", *args, **kwargs):
        builtins.open(path, mode, *args, **kwargs).close()
        raise KeyboardInterrupt

    monkeypatch.setattr(recorder_module, "open", open_then_interrupted, raising=False)
    with pytest.raises(KeyboardInterrupt), store.recorder(make_header("ctrl-c-at-open"), {"scene.xml": SCENE_XML}):
        pass
    assert store.trial_file("ctrl-c-at-open").exists()
    assert [t.id for t in store.trials()] == ["ctrl-c-at-open"] and store.get("ctrl-c-at-open").outcome == "incomplete"


def test_recorder_refuses_wrong_use(store):
    header = make_header("misuse")
    with pytest.raises(RecorderError, match="scene_sha256"):
        store.recorder(header, {"scene.xml": b"<mujoco/>"})
    rec = store.recorder(header, {"scene.xml": SCENE_XML})
    with pytest.raises(RecorderError, match="not entered"):
        rec.emit(Event(event="note", message="x"))
    with rec:
        with pytest.raises(RecorderError, match="finish"):
            rec.emit(make_outcome([], 0.0))
        with pytest.raises(RecorderError, match="not a record type"):
            rec.emit({"event": "note"})
        with pytest.raises(RecorderError, match="sim_time_s"):
            rec.emit(Event(sim_time_s=float("nan"), event="note", message="x"))
        rec.finish(make_outcome([], 0.0))
    with pytest.raises(RecorderError, match="finished"):
        rec.emit(Event(event="note", message="x"))
    with pytest.raises(TrialExists, match="misuse"), store.recorder(header, {"scene.xml": SCENE_XML}):
        pass


def test_outcome_wall_time_is_measured_when_not_given(store):
    with store.recorder(make_header("walltime"), {}) as rec:
        rec.emit(Event(sim_time_s=0.1, event="note", message="x"))
        summary = rec.finish(make_outcome([], 0.1).model_copy(update={"wall_time_s": 0.0}))
    assert summary.wall_time_s > 0
    assert json.loads(store.read_trial("walltime").outcome.model_dump_json())["wall_time_s"] == summary.wall_time_s


def test_file_is_self_describing_for_ros_tools_and_json_schema(recorded):
    """Every CDR channel decodes with only the ros2msg schema in the file (what Foxglove does), and every
    JSON message validates against its channel's JSON Schema."""
    jsonschema = pytest.importorskip("jsonschema")
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store, summary, _ = recorded
    fresh = get_typestore(Stores.EMPTY)
    checked = Counter()
    with open(store.path / summary.file, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            if channel.message_encoding == "cdr":
                if schema.name not in fresh.fielddefs:
                    fresh.register(get_types_from_msg(schema.data.decode(), schema.name))
                decoded = fresh.deserialize_cdr(message.data, schema.name)
                assert decoded.__msgtype__ == schema.name
            else:
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            checked[channel.message_encoding] += 1
    assert checked["cdr"] > 1000 and checked["json"] > 50


def test_numpy_values_in_free_form_fields_are_written_as_json(store):


    with store.recorder(make_header("numpy"), {}) as rec:
        rec.emit(ApiResult(sim_time_s=0.1, call_id=0, function="detect_object",
                           result={"position": np.array([0.01, -0.02, 0.0]), "count": np.int64(2)}))
        with pytest.raises(RecorderError, match="ApiResult of trial 'numpy'.*object"):
            rec.emit(ApiResult(sim_time_s=0.2, call_id=1, function="f", result=object()))
        rec.finish(make_outcome([], 0.2))
    results = store.read_trial("numpy").records_of(ApiResult)
    assert len(results) == 1 and results[0].result == {"position": [0.01, -0.02, 0.0], "count": 2}


def test_invalid_trial_id_is_refused(store):
    from sufia.errors import UsageError

    with pytest.raises(UsageError, match="invalid trial id '../escape'"):
        store.recorder(make_header("../escape"), {})


def test_reading_without_sensors_gives_the_json_records_and_the_same_chain(recorded):
    from sufia.records import CameraMeta, JsonRecord, SimCheckpoint

    store, summary, _emitted = recorded
    full = store.read_trial(summary.id)
    light = store.read_trial(summary.id, sensors=False)
    assert light.chain_head == full.chain_head and light.message_count == full.message_count
    assert all(isinstance(r, JsonRecord) for r in light.records)
    expected = [r.meta if isinstance(r, FrameRecord) else r for r in full.records
                if isinstance(r, (JsonRecord, FrameRecord)) and not isinstance(r, SimCheckpoint)]
    assert light.records == expected and len(light.records_of(CameraMeta)) == 4


def test_provenance_names_the_software():
    from sufia.store.provenance import current_operator, software_versions

    versions = software_versions()
    assert {"python", "mcap", "rosbags", "mujoco"} <= versions.keys()
    assert current_operator("dr. who") == "dr. who" and current_operator()


def test_emit_from_two_threads_keeps_every_record_whole(store):
    import threading

    config = StreamConfig(duration_s=0.4, frame_rate_hz=10.0, resolution=64)
    records = list(record_stream(config))
    with store.recorder(make_header("threads"), {}) as rec:
        threads = [threading.Thread(target=lambda part: [rec.emit(r) for r in part], args=(records[i::2],))
                   for i in range(2)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        rec.finish(make_outcome(records, 0.4))
    trial = store.read_trial("threads", require_complete=True)
    assert len(trial.records) == len(records) + 2
    assert len(trial.records_of(FrameRecord)) == sum(isinstance(r, FrameRecord) for r in records)
