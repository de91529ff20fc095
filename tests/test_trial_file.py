"""A real simulated trial's file, read back by the reference tools: mcap's reader with CRC
validation, and rosbags' AnyReader on the exported bags."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from trial_helpers import open_store

from sufia.records import ApiCall, ArmState
from sufia.runner import TrialSpec, run_trial
from sufia.store.bags import export_trial


@pytest.fixture(scope="module")
def handover(tmp_path_factory):
    store = open_store(tmp_path_factory.mktemp("trial_file"))
    summary = run_trial(TrialSpec(task="needle_handover", seed=1), store)
    assert summary.success, summary.reason
    return store, summary


def test_mcap_reader_with_crcs_finds_every_record_kind_at_its_rate(handover):
    store, summary = handover
    with open(store.trial_file(summary.id), "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        counts = Counter(channel.topic for _schema, channel, _message in reader.iter_messages())
        attachments = {a.name for a in reader.iter_attachments()}
    records = store.read_trial(summary.id).records
    perception_calls = sum(isinstance(r, ApiCall) and r.function in ("detect_object", "verify_object") for r in records)
    assert {"scene.xml", "prompt_template"} <= attachments
    assert counts["/sufia/trial"] == 1 and counts["/sufia/outcome"] == 1
    assert counts["/sufia/llm/request"] == counts["/sufia/llm/response"] == summary.llm_calls
    assert counts["/sufia/api/call"] == counts["/sufia/api/result"] > summary.planning_steps - 1
    assert counts["/sufia/code"] >= summary.llm_calls
    for topic in ("/camera/color/image_raw", "/camera/depth/image_raw", "/camera/segmentation", "/camera/color/camera_info"):
        assert counts[topic] == perception_calls  # one frame at every perception query
    for arm in ("PSM1", "PSM2"):  # robot state at 50 Hz of simulated time
        for topic in (f"/{arm}/measured_js", f"/{arm}/measured_cp", f"/{arm}/jaw/measured_js"):
            assert abs(counts[topic] - 50 * summary.sim_time_s) <= 2, (topic, counts[topic], summary.sim_time_s)
    assert abs(counts["/tf"] - 50 * summary.sim_time_s) <= 2
    assert abs(counts["/sim/state"] - 5 * summary.sim_time_s) <= 3
    assert counts["/sufia/event"] >= 4  # verify results, grasps, releases


@pytest.mark.parametrize("fmt", ["rosbag2", "ros1"])
def test_exported_bags_give_the_recorded_joint_states(handover, tmp_path, fmt):
    store, summary = handover
    out = tmp_path / ("bag" if fmt == "rosbag2" else "trial.bag")
    export_trial(store, summary.id, fmt, out)
    recorded = [r for r in store.read_trial(summary.id).records if isinstance(r, ArmState) and r.arm == "PSM2"]
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        connections = [c for c in reader.connections if c.topic == "/PSM2/measured_js"]
        positions = [reader.deserialize(raw, c.msgtype).position for c, _t, raw in reader.messages(connections=connections)]
    assert len(positions) == len(recorded) > 100
    np.testing.assert_array_equal(np.array(positions), np.array([r.positions for r in recorded]))
