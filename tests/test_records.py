"""The record contract: stable kinds, documented fields, one union, and files that name records
by kind (while files of format 1, which named them by class, still read back)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from pydantic import BaseModel

from sufia.records import (
    FORMAT_VERSION,
    JSON_KINDS,
    JSON_RECORD_ADAPTER,
    JSON_TOPICS,
    SENSOR_TYPES,
    ApiCall,
    ArmState,
    CameraFrame,
    CameraIntrinsics,
    FrameRecord,
    Kind,
    ObjectPoses,
    SimCheckpoint,
    kind_of,
)
from sufia.records.names import RECORD_KEY, SCHEMA_PREFIX, canonical_record_key, record_key_kind
from sufia.store.errors import CorruptTrialFile
from sufia.store.reader import read_trial_file
from sufia.store.ros_channels import VIEWER_PREFIX
from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial

LEGACY_FILES = sorted((Path(__file__).resolve().parent.parent / "fixtures" / "trials" / "v0.1.0" / "trials").glob("*.mcap"))
KINDS = {v for k, v in vars(Kind).items() if not k.startswith("_")}


def channel_metadata(path: Path) -> list[tuple[str, str, str]]:
    """(topic, schema name, sufia.record) of every channel, as mcap's own reader sees them."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(c.topic, summary.schemas[c.schema_id].name, c.metadata.get(RECORD_KEY, "")) for c in summary.channels.values()]


def test_every_record_type_has_one_stable_kind():
    kinds = [kind_of(t) for t in (*JSON_TOPICS, *SENSOR_TYPES)]
    assert len(kinds) == len(set(kinds)) and set(kinds) == KINDS
    assert kind_of(ApiCall) == "api_call" and kind_of(ArmState) == "arm_state" and kind_of(FrameRecord) == "camera_frame"
    with pytest.raises(ValueError, match="not a record type"):
        kind_of(dict)


def test_every_field_of_every_record_is_documented():
    undocumented = []
    for cls in JSON_TOPICS:
        undocumented += [f"{cls.__qualname__}.{n}" for n, f in cls.model_fields.items() if not f.description]
        for field in cls.model_fields.values():  # nested models (ModelInfo, ChatMessage, ...) too
            nested = field.annotation
            for inner in getattr(nested, "__args__", (nested,)):
                if isinstance(inner, type) and issubclass(inner, BaseModel) and inner is not cls:
                    undocumented += [f"{inner.__qualname__}.{n}" for n, f in inner.model_fields.items() if not f.description]
    for cls in (*SENSOR_TYPES, CameraFrame, CameraIntrinsics):
        undocumented += [f"{cls.__qualname__}.{f.name}" for f in dataclasses.fields(cls) if not f.metadata.get("description")]
    assert not undocumented, undocumented


def test_json_records_form_one_union_tagged_by_kind():
    checkpoint = SimCheckpoint(sim_time_s=0.25, step=125, state=np.array([0.1, -2.5e-300, np.pi]), sha256="ab")
    call = ApiCall(call_id=3, block_index=1, function="detect_object", arguments={"name": "needle"})
    for record in (checkpoint, call):
        back = JSON_RECORD_ADAPTER.validate_json(record.model_dump_json())
        assert type(back) is type(record) and back == record
    assert checkpoint.state.tobytes() == np.array([0.1, -2.5e-300, np.pi]).tobytes()  # bit for bit
    assert set(JSON_KINDS) == {kind_of(t) for t in JSON_TOPICS}
    with pytest.raises(ValueError, match="kind"):
        JSON_RECORD_ADAPTER.validate_python({"kind": "no_such_kind"})


def test_sim_checkpoint_schema_is_generated_from_the_model():
    schema = SimCheckpoint.model_json_schema()
    assert {"step", "sha256", "shape", "state_f64le_b64"} <= set(schema["required"])
    assert schema["properties"]["state_f64le_b64"]["contentEncoding"] == "base64"


def test_legacy_class_names_map_to_kinds():
    assert canonical_record_key("json:TrialHeader") == "trial"
    assert canonical_record_key("json:CameraMeta") == "camera_meta"
    assert canonical_record_key("ArmState:jaw:PSM2") == "arm_state:jaw:PSM2"
    assert canonical_record_key("FrameRecord:segmentation") == "camera_frame:segmentation"
    assert canonical_record_key("SimCheckpoint") == "sim_checkpoint"
    assert canonical_record_key("ObjectPoses") == "object_poses"
    for key in ("trial", "arm_state:js:PSM1", "camera_frame:color", "sim_checkpoint"):
        assert canonical_record_key(key) == key
    assert record_key_kind("arm_state:cp:PSM1") == "arm_state"


def test_files_written_now_name_every_channel_by_kind(tmp_path):
    with Store.open(tmp_path / "store", create=True) as store:
        summary, _ = record_trial(store, "kinds", StreamConfig(duration_s=1.0))
        path = store.path / summary.file
        trial = store.read_trial(summary.id)
    # Viewer channels (/tf_static, /rosout, markers) are derived from the records, not records themselves.
    channels = [c for c in channel_metadata(path) if not c[2].startswith(VIEWER_PREFIX)]
    keys = {key for _, _, key in channels}
    assert {record_key_kind(k) for k in keys} == KINDS
    assert all(canonical_record_key(k) == k for k in keys), keys
    for topic, schema_name, key in channels:
        if key in JSON_KINDS:
            assert schema_name == SCHEMA_PREFIX + key, (topic, schema_name)
    assert trial.header.version == FORMAT_VERSION
    assert [type(r) for r in trial.records_of(ObjectPoses)] and all(isinstance(r, ArmState) for r in trial.records_of(ArmState))


@pytest.mark.parametrize("path", LEGACY_FILES[:2], ids=lambda p: p.stem)
def test_files_of_format_1_name_records_by_class_and_still_read_back(path):
    keys = {key for _, _, key in channel_metadata(path)}
    assert "json:TrialHeader" in keys and "SimCheckpoint" in keys and any(k.startswith("ArmState:") for k in keys)
    trial = read_trial_file(path)
    assert trial.complete and trial.header.version == 1 and trial.outcome is not None
    assert {kind_of(type(r)) for r in trial.records} >= {"trial", "llm_request", "api_call", "arm_state", "object_poses",
                                                          "sim_checkpoint", "camera_frame", "outcome"}
    frames = trial.records_of(FrameRecord)
    assert frames and all(f.meta.call_id is None for f in frames)  # format 1 did not record it


def test_a_file_of_a_newer_format_is_refused_by_name(tmp_path):
    with Store.open(tmp_path / "store", create=True) as store:
        summary, _ = record_trial(store, "future", StreamConfig(duration_s=0.2, frame_rate_hz=0.0),
                                  version=FORMAT_VERSION + 1)
        with pytest.raises(CorruptTrialFile, match=f"format version {FORMAT_VERSION + 1} is newer"):
            read_trial_file(store.path / summary.file)


def test_canonical_json_is_sorted_compact_utf8_and_takes_numpy():
    from sufia.records.canonical import canonical_bytes, canonical_json

    assert canonical_json({"b": [1, 2], "a": "Nadel – 20 µm"}) == '{"a":"Nadel – 20 µm","b":[1,2]}'
    assert canonical_json({"p": np.array([0.5, 1.0]), "n": np.int64(3), "t": (1, 2)}) == '{"n":3,"p":[0.5,1.0],"t":[1,2]}'
    assert canonical_bytes({"a": "µ"}) == '{"a":"µ"}'.encode()
    with pytest.raises(TypeError, match="object"):
        canonical_json({"x": object()})


def test_request_hashes_of_format_1_files_are_unchanged():
    """The request hash is recomputed the same way: exact replay looks recorded answers up by it."""
    from sufia.llm.base import request_sha256
    from sufia.records import LLMRequest

    for path in LEGACY_FILES:
        for request in read_trial_file(path, sensors=False).records_of(LLMRequest):
            assert request_sha256(request.model_id, request.messages, request.parameters) == request.request_sha256
