"""ROS interoperability: exported bags read back with rosbags' AnyReader; a dVRK bag imports as a trial."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from sufia.errors import UsageError
from sufia.records import ArmState, FrameRecord
from sufia.store.bags import export_trial, import_bag
from sufia.store.codecs import RosMessage
from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
START_NS = 1_797_148_800 * 10**9  # synthetic header's started_at, 2026-12-13T08:00:00Z


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    store = Store.open(tmp_path_factory.mktemp("bags") / "store", create=True)
    summary, emitted = record_trial(store, "export-me", StreamConfig(duration_s=1.0, frame_rate_hz=2.0))
    yield store, summary, emitted
    store.close()


def joint_states_from_bag(path):
    out = {}
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for connection, timestamp, raw in reader.messages():
            if connection.topic.endswith("/measured_js") and "/jaw/" not in connection.topic:
                message = reader.deserialize(raw, connection.msgtype)
                out.setdefault(connection.topic, []).append((timestamp, tuple(message.name), message.position.copy()))
        topics = {c.topic: c.msgtype for c in reader.connections}
    return out, topics


@pytest.mark.parametrize("fmt", ["rosbag2", "ros1"])
def test_exported_bag_reads_back_with_the_same_joint_states(trial, tmp_path, fmt):
    store, summary, emitted = trial
    out = tmp_path / ("bag" if fmt == "rosbag2" else "trial.bag")
    report = export_trial(store, summary.id, fmt, out)
    joint_states, topics = joint_states_from_bag(out)
    assert topics["/PSM1/measured_js"] == "sensor_msgs/msg/JointState"
    assert topics["/camera/color/image_raw"] == "sensor_msgs/msg/Image"
    assert topics["/tf"] == "tf2_msgs/msg/TFMessage" and "/sufia/trial" not in topics
    for arm in ("PSM1", "PSM2"):
        sent = [r for r in emitted if isinstance(r, ArmState) and r.arm == arm]
        got = joint_states[f"/{arm}/measured_js"]
        assert len(got) == len(sent) == 50
        for (timestamp, names, position), state in zip(got, sent):
            # bag time = the trial's start (wall clock) + sim time
            assert names == state.joint_names and timestamp == START_NS + round(state.sim_time_s * 1e9)
            np.testing.assert_array_equal(position, state.positions)
    frames = sum(isinstance(r, FrameRecord) for r in emitted)
    assert report.topics["/camera/depth/image_raw"] == frames
    if fmt == "rosbag2":
        (bag_file,) = [p for p in out.iterdir() if p.suffix == ".mcap"]
        with open(bag_file, "rb") as f:  # zstd chunks inside the MCAP storage (rosbag2's zstd storage presets)
            assert {c.compression for c in make_reader(f).get_summary().chunk_indexes} == {"zstd"}


def test_export_refuses_to_overwrite_and_unknown_format(trial, tmp_path):
    store, summary, _ = trial
    with pytest.raises(UsageError, match="ros3"):
        export_trial(store, summary.id, "ros3", tmp_path / "x")
    (tmp_path / "taken").mkdir()
    with pytest.raises(UsageError, match="taken"):
        export_trial(store, summary.id, "rosbag2", tmp_path / "taken")


def write_dvrk_bag(path, seconds=1.0):
    """A dVRK-style rosbag2 recording: CRTK topics of PSM1 at 100 Hz and endoscope images at 10 Hz."""
    t0 = 1_700_000_000_000_000_000
    T = TYPESTORE.types
    rng = np.random.default_rng(3)
    positions = []
    with Ros2Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection("/PSM1/measured_js", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
        cp = writer.add_connection("/PSM1/measured_cp", "geometry_msgs/msg/PoseStamped", typestore=TYPESTORE)
        jaw = writer.add_connection("/PSM1/jaw/measured_js", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
        img = writer.add_connection("/ECM/left/image_raw", "sensor_msgs/msg/Image", typestore=TYPESTORE)
        for k in range(int(seconds * 100)):
            t = t0 + k * 10_000_000
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="PSM1")
            q = rng.standard_normal(6)
            positions.append(q)
            writer.write(js, t, TYPESTORE.serialize_cdr(T["sensor_msgs/msg/JointState"](
                header=header, name=[f"j{i}" for i in range(6)], position=q, velocity=np.zeros(6), effort=np.zeros(6)),
                "sensor_msgs/msg/JointState"))
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=-0.1),
                                               orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            writer.write(cp, t, TYPESTORE.serialize_cdr(T["geometry_msgs/msg/PoseStamped"](header=header, pose=pose),
                                                        "geometry_msgs/msg/PoseStamped"))
            writer.write(jaw, t, TYPESTORE.serialize_cdr(T["sensor_msgs/msg/JointState"](
                header=header, name=["jaw"], position=np.array([0.2]), velocity=np.zeros(1), effort=np.zeros(1)),
                "sensor_msgs/msg/JointState"))
            if k % 10 == 0:
                data = rng.integers(0, 255, 640 * 480 * 3, dtype=np.uint8)
                writer.write(img, t, TYPESTORE.serialize_cdr(T["sensor_msgs/msg/Image"](
                    header=header, height=480, width=640, encoding="rgb8", is_bigendian=0, step=640 * 3, data=data),
                    "sensor_msgs/msg/Image"))
    return positions


def test_imported_dvrk_bag_becomes_an_imported_trial_in_trial_ls(tmp_path):
    bag = tmp_path / "dvrk_session"
    positions = write_dvrk_bag(bag)
    with Store.open(tmp_path / "store", create=True) as store:
        summary = import_bag(store, bag)
        assert summary.imported and summary.status == "complete" and summary.task == "imported"
        trial = store.read_trial(summary.id, require_complete=True)
        js = [r for r in trial.records if isinstance(r, RosMessage) and r.topic == "/PSM1/measured_js"]
        assert len(js) == 100
        np.testing.assert_array_equal(js[5].message.position, positions[5])
        assert js[5].log_time_ns == 5 * 10_000_000
        images = [r for r in trial.records if isinstance(r, RosMessage) and r.topic == "/ECM/left/image_raw"]
        assert len(images) == 10 and images[0].message.width == 640
        # the imported trial exports again
        export_trial(store, summary.id, "ros1", tmp_path / "again.bag")
        again, _ = joint_states_from_bag(tmp_path / "again.bag")
        np.testing.assert_array_equal(again["/PSM1/measured_js"][5][2], positions[5])
    result = subprocess.run([sys.executable, "-c", "from sufia.cli.main import main; main()", "trial", "ls", "--store", str(tmp_path / "store"),
                             "--format", "json"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    listed = json.loads(result.stdout)["trials"]
    assert [(t["id"], t["imported"]) for t in listed] == [(summary.id, True)]


def test_import_of_a_missing_or_unreadable_bag_names_it(tmp_path):
    with Store.open(tmp_path / "store", create=True) as store:
        with pytest.raises(UsageError, match="nothere"):
            import_bag(store, tmp_path / "nothere")
        (tmp_path / "junk.bag").write_bytes(b"not a bag at all")
        with pytest.raises(UsageError, match="junk.bag"):
            import_bag(store, tmp_path / "junk.bag")
        assert store.trials() == []


def test_ros1_bag_imports_with_the_same_joint_states(trial, tmp_path):
    store, summary, emitted = trial
    bag = tmp_path / "from_trial.bag"
    export_trial(store, summary.id, "ros1", bag)
    with Store.open(tmp_path / "review", create=True) as review:
        imported = import_bag(review, bag)
        trial_file = review.read_trial(imported.id)
    assert trial_file.header.scenario["bag_format"] == "ros1"
    js = [r for r in trial_file.records if isinstance(r, RosMessage) and r.topic == "/PSM2/measured_js"]
    sent = [r for r in emitted if isinstance(r, ArmState) and r.arm == "PSM2"]
    assert len(js) == len(sent)
    for message, state in zip(js, sent):
        np.testing.assert_array_equal(message.message.position, state.positions)
        assert tuple(message.message.name) == state.joint_names


def test_store_survives_pickling_and_fork(trial, tmp_path):
    import multiprocessing
    import pickle

    store, summary, _ = trial
    again = pickle.loads(pickle.dumps(store))
    assert again.get(summary.id) == store.get(summary.id)
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(2) as pool:
        ids = pool.map_async(_record_in_worker, [(store, f"forked-{i}") for i in range(2)]).get(timeout=60)
    assert {store.get(i).status for i in ids} == {"complete"}


def _record_in_worker(args):
    store, trial_id = args
    # 512x512 frames: their payloads go through the recorder's hashing thread, which a fork must not inherit dead
    summary, _ = record_trial(store, trial_id, StreamConfig(duration_s=0.3, frame_rate_hz=5.0, resolution=512))
    return summary.id
