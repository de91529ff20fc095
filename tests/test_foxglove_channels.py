"""Real trials of every task open the way Foxglove and RViz read them: every ROS 2 message decodes
with the TypeScript libraries Foxglove itself uses (@mcap/core's seeking reader,
@foxglove/rosmsg2-serialization) and with rosbags; /tf_static places the endoscope and its optical
frame; the segmentation is 16UC1; /rosout tells the story; the markers follow the simulated poses;
log_time is the trial's start plus sim time."""

from __future__ import annotations

import json
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from trial_helpers import open_store

from sufia.records import ArmState, Event, LLMResponse, ObjectPoses
from sufia.runner import TrialSpec, run_trial
from sufia.store.ros_channels import epoch_ns
from sufia.store.video import DEFAULT_VIDEO_RATE_HZ

JS = Path(__file__).parent / "js"
TASKS = ("needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion")
VIEWER_TOPICS = ("/tf_static", "/rosout", "/scene/markers", "/camera/video/compressed")


def _decoder_ready() -> str | None:
    """Why the TypeScript decoder cannot run, or None once `npm ci` has installed it."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        return "node/npm are not installed"
    if not (JS / "node_modules" / "@mcap" / "core").is_dir():
        result = subprocess.run(["npm", "ci", "--no-audit", "--no-fund"], cwd=JS, capture_output=True, text=True)
        if result.returncode != 0:
            return f"npm ci in tests/js failed: {result.stderr.strip()[-300:]}"
    return None


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    store = open_store(tmp_path_factory.mktemp("foxglove"))
    out = {task: run_trial(TrialSpec(task=task, seed=1), store) for task in TASKS}  # default recording: video on
    yield store, out
    store.close()


def typescript_decode(path: Path) -> dict:
    result = subprocess.run(["node", str(JS / "decode.mjs"), str(path)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def rosbags_decode(path: Path) -> tuple[Counter, dict[str, list]]:
    """Every CDR message deserialized by rosbags from the file's own message definitions."""
    typestore = get_typestore(Stores.EMPTY)
    counts, decoded = Counter(), {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            if channel.message_encoding != "cdr":
                continue
            if schema.name not in typestore.types:
                typestore.register(get_types_from_msg(schema.data.decode(), schema.name))
            msg = typestore.deserialize_cdr(message.data, schema.name)
            counts[channel.topic] += 1
            if channel.topic in VIEWER_TOPICS or channel.topic == "/tf":
                decoded.setdefault(channel.topic, []).append((message.log_time, msg))
    return counts, decoded


@pytest.mark.parametrize("task", TASKS)
def test_every_ros_message_decodes_with_foxglove_libraries_and_rosbags(trials, task):
    reason = _decoder_ready()
    if reason:
        pytest.skip(f"independent TypeScript decoder unavailable: {reason}")
    store, summaries = trials
    path = store.trial_file(summaries[task].id)
    doc = typescript_decode(path)
    topics = doc["topics"]
    assert int(doc["summary_message_count"]) == sum(t["count"] for t in topics.values())  # seeking reader, summary
    for topic, entry in topics.items():
        assert entry["decoded"] == entry["count"] > 0, topic
    cdr = {t: e for t, e in topics.items() if e["encoding"] == "cdr"}
    assert cdr["/tf_static"]["schema"] == "tf2_msgs/msg/TFMessage"
    assert cdr["/rosout"]["schema"] == "rcl_interfaces/msg/Log"
    assert cdr["/scene/markers"]["schema"] == "visualization_msgs/msg/MarkerArray"
    assert cdr["/scene/markers"]["count"] == cdr["/tf"]["count"]  # at the state rate
    samples = doc["samples"]
    assert samples["stamps_match_log_time"]
    assert [(t["parent"], t["child"]) for t in samples["tf_static"]][:2] == [
        ("world", "endoscope"), ("endoscope", "endoscope_optical_frame")]
    images = samples["images"]
    assert images["/camera/segmentation"]["encoding"] == "16UC1" and images["/camera/depth/image_raw"]["encoding"] == "32FC1"
    assert {i["frame_id"] for i in images.values()} == {"endoscope_optical_frame"}
    video = samples["compressed"]["/camera/video/compressed"]
    assert video["format"] == "jpeg" and video["frame_id"] == "endoscope_optical_frame"
    assert DEFAULT_VIDEO_RATE_HZ > 0  # on by default: every default trial has its video
    # one frame per 1 / rate of sim time from t = 0, each a whole JPEG
    assert video["count"] == video["whole_jpegs"] == int(summaries[task].sim_time_s * DEFAULT_VIDEO_RATE_HZ + 1e-6) + 1
    # rosbags reads the same messages, and the same values
    counts, decoded = rosbags_decode(path)
    assert counts == Counter({t: e["count"] for t, e in cdr.items()})
    assert [m.msg[:200] for _t, m in decoded["/rosout"]] == [r["msg"] for r in samples["rosout"]]
    header = store.read_trial(summaries[task].id).header
    assert int(doc["first_log_time_ns"]) == epoch_ns(header) > 1_700_000_000 * 10**9  # a 2023+ date, not 1970


def test_tf_static_puts_the_optical_frame_where_the_recorded_camera_pose_is(trials):
    store, summaries = trials
    trial = store.read_trial(summaries["needle_lift"].id)
    _counts, decoded = rosbags_decode(trial.path)
    (_t, tf), = decoded["/tf_static"]
    world_from = {}
    for t in tf.transforms:
        q = t.transform.rotation
        r = np.array([[1 - 2 * (q.y**2 + q.z**2), 2 * (q.x*q.y - q.z*q.w), 2 * (q.x*q.z + q.y*q.w)],
                      [2 * (q.x*q.y + q.z*q.w), 1 - 2 * (q.x**2 + q.z**2), 2 * (q.y*q.z - q.x*q.w)],
                      [2 * (q.x*q.z - q.y*q.w), 2 * (q.y*q.z + q.x*q.w), 1 - 2 * (q.x**2 + q.y**2)]])
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = r, [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]
        world_from[t.child_frame_id] = world_from.get(t.header.frame_id, np.eye(4)) @ m
    frames = [r for r in trial.records if type(r).__name__ == "FrameRecord"]
    assert frames
    np.testing.assert_allclose(world_from["endoscope_optical_frame"], frames[0].frame.world_from_camera, atol=1e-9)
    # REP 103 body frame: x forward = the optical z axis
    np.testing.assert_allclose(world_from["endoscope"][:3, 0], frames[0].frame.world_from_camera[:3, 2], atol=1e-9)


def test_markers_follow_the_simulated_needle_and_jaws(trials):
    store, summaries = trials
    trial = store.read_trial(summaries["needle_lift"].id)
    _counts, decoded = rosbags_decode(trial.path)
    poses = trial.records_of(ObjectPoses)
    arms = [r for r in trial.records_of(ArmState) if r.arm == "PSM1"]
    markers = decoded["/scene/markers"]
    assert len(markers) == len(poses)
    for index in (0, len(poses) // 2, len(poses) - 1):
        array = markers[index][1].markers
        needle = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in array if m.ns == "needle"])
        jaws = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in array if m.ns == "PSM1_jaws"])
        assert len(needle) >= 3 and len(jaws) == 2
        needle_at = poses[index].poses["needle"][0]
        assert np.linalg.norm(needle.mean(axis=0) - needle_at) < 0.02  # the arc's segments around its body
        assert np.all(np.linalg.norm(jaws - arms[index].tip_position, axis=1) < 0.011)  # jaws end at the tip
    assert {m.ns for m in markers[0][1].markers} >= {"table", "tissue_pad"}


def test_rosout_tells_the_trials_story(trials):
    store, summaries = trials
    trial = store.read_trial(summaries["needle_lift"].id)
    _counts, decoded = rosbags_decode(trial.path)
    lines = [m for _t, m in decoded["/rosout"]]
    responses = trial.records_of(LLMResponse)
    events = trial.records_of(Event)
    assert sum(m.name == "sufia.llm" and m.msg.startswith("response") for m in lines) == len(responses)
    assert sum(m.name == "sufia.event" for m in lines) == len(events)
    assert lines[-1].name == "sufia.outcome" and lines[-1].msg.startswith(trial.outcome.outcome)
    # the Log stamps are the trial clock: epoch + the record's sim time
    epoch = epoch_ns(trial.header)
    event_lines = [(t, m) for t, m in decoded["/rosout"] if m.name == "sufia.event"]
    for (t, m), event in zip(event_lines, events):
        assert t == m.stamp.sec * 10**9 + m.stamp.nanosec
        assert abs((t - epoch) / 1e9 - event.sim_time_s) < 1e-9 and event.event in m.msg


def test_video_stream_is_steady_in_sim_time_and_decodes(trials):
    import io

    from PIL import Image

    store, summaries = trials
    trial = store.read_trial(summaries["needle_handover"].id)
    _counts, decoded = rosbags_decode(trial.path)
    frames = decoded["/camera/video/compressed"]
    epoch = epoch_ns(trial.header)
    times = [(t - epoch) / 1e9 for t, _m in frames]
    period = 1.0 / DEFAULT_VIDEO_RATE_HZ
    assert times == pytest.approx([k * period for k in range(len(frames))], abs=1e-9)  # the default rate, state-aligned
    for _t, m in frames[:: max(1, len(frames) // 4)]:
        image = Image.open(io.BytesIO(bytes(m.data)))
        assert image.format == "JPEG" and image.size == (256, 256)
        assert np.asarray(image).std() > 5  # a picture of the scene, not a blank buffer
    # the stream is viewer-only: the records read back hold no trace of it
    assert "/camera/video/compressed" not in {getattr(r, "topic", "") for r in trial.records}


def test_video_frames_are_the_same_bytes_in_another_process(trials):
    """The first frame (t = 0, before anything moves) drawn and encoded again in a fresh process, with
    its own GL context: the same JPEG bytes, so the same trial gives the same video."""
    import hashlib
    import sys

    store, summaries = trials
    trial = store.read_trial(summaries["needle_lift"].id)
    _counts, decoded = rosbags_decode(trial.path)
    (_t, first), *_ = decoded["/camera/video/compressed"]
    script = ("import hashlib; from sufia.tasks.base import get_task; from sufia.store.video import VIDEO_SIZE, encode_jpeg\n"
              "task = get_task('needle_lift')\n"
              "with task.build(task.sample_scenario(1)) as ws:\n"
              "    print(hashlib.sha256(encode_jpeg(ws.render_preview(VIDEO_SIZE))).hexdigest())\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == hashlib.sha256(bytes(first.data)).hexdigest()



def test_video_frames_are_pillows_jpeg_bytes():
    """Frames were encoded by Pillow before OpenCV (store/video.py): the same pixels must still give
    Pillow's bytes at its settings then, so the same trial gives the same file as before."""
    import io

    from PIL import Image

    from sufia.store.video import JPEG_QUALITY, VIDEO_SIZE, encode_jpeg
    from sufia.tasks.base import get_task

    for name in TASKS:
        task = get_task(name)
        with task.build(task.sample_scenario(2)) as ws:
            rgb = ws.render_preview(VIDEO_SIZE)
        out = io.BytesIO()
        Image.fromarray(rgb, "RGB").save(out, format="JPEG", quality=JPEG_QUALITY, optimize=False, progressive=False,
                                         subsampling=2)
        assert encode_jpeg(rgb) == out.getvalue(), name


def test_rosbag2_export_of_a_default_trial_carries_its_video(trials, tmp_path):
    import io

    from PIL import Image
    from rosbags.highlevel import AnyReader

    from sufia.store.bags import export_trial

    store, summaries = trials
    report = export_trial(store, summaries["needle_lift"].id, "rosbag2", tmp_path / "bag")
    expected = int(summaries["needle_lift"].sim_time_s * DEFAULT_VIDEO_RATE_HZ + 1e-6) + 1
    assert report.topics["/camera/video/compressed"] == expected
    with AnyReader([tmp_path / "bag"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        (connection,) = [c for c in reader.connections if c.topic == "/camera/video/compressed"]
        assert connection.msgtype == "sensor_msgs/msg/CompressedImage"
        images = [reader.deserialize(raw, connection.msgtype) for _c, _t, raw in reader.messages(connections=[connection])]
    assert len(images) == expected and {m.format for m in images} == {"jpeg"}
    assert Image.open(io.BytesIO(bytes(images[-1].data))).size == (256, 256)


def test_compressed_image_packing_equals_rosbags():
    from sufia.store.video import compressed_image

    T = get_typestore(Stores.ROS2_HUMBLE)
    for frame_id, fmt, data in (("endoscope_optical_frame", "jpeg", b"\xff\xd8abc"), ("a", "png", b""), ("abcd", "jpeg", b"x" * 7)):
        message = T.types["sensor_msgs/msg/CompressedImage"](
            header=T.types["std_msgs/msg/Header"](stamp=T.types["builtin_interfaces/msg/Time"](sec=1_797_148_800, nanosec=5),
                                                  frame_id=frame_id),
            format=fmt, data=np.frombuffer(data, np.uint8))
        assert compressed_image(1_797_148_800 * 10**9 + 5, frame_id, fmt, data) == bytes(
            T.serialize_cdr(message, "sensor_msgs/msg/CompressedImage"))


def test_marker_array_patching_equals_rosbags():
    """The per-trial layout, patched with new stamps and poses, is the bytes rosbags would serialize."""
    from sufia.store import markers as mk

    entries = [(("needle", i, mk.CYLINDER, (1.0, 0.5, 0.2, 1.0)), (0.001, 0.001, 0.01)) for i in range(3)]
    entries += [((ns, 0, mk.CUBE, (0.7, 0.7, 0.8, 1.0)), (0.1, 0.2, 0.3)) for ns in ("a", "ab", "abc", "abcd", "abcde", "PSM1_jaws")]
    layout = mk._Layout.of(entries)
    rng = np.random.default_rng(3)
    for stamp in ((1_797_148_800, 123), (1_797_148_805, 999_999_999)):
        poses = rng.normal(size=(len(entries), 7))
        expected = mk.serialize_markers([mk._marker(*key, tuple(pose), scale, stamp)
                                         for (key, scale), pose in zip(entries, poses)])
        assert layout.message(stamp, poses) == expected


@pytest.mark.parametrize("task", ["needle_lift", "needle_handover"])
def test_foxglove_layout_names_only_topics_the_trial_file_has(trials, task, tmp_path):
    import sys

    from sufia.store.foxglove_layout import named_topics

    store, summaries = trials
    out = tmp_path / "layout.json"
    result = subprocess.run([sys.executable, "-m", "sufia.cli", "foxglove-layout", "--trial", summaries[task].id,
                             "--store", str(store.path), "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    layout = json.loads(out.read_text())
    with open(store.trial_file(summaries[task].id), "rb") as f:
        file_topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    named = named_topics(layout)
    assert named <= file_topics, named - file_topics
    assert {"/camera/video/compressed", "/scene/markers", "/rosout", "/PSM1/jaw/measured_js"} <= named
    assert ("/PSM2/measured_cp" in named) == (task == "needle_handover")  # one-arm trials get no PSM2 lines
    panels = set(layout["configById"])
    in_tree, stack = set(), [layout["layout"]]
    while stack:
        node = stack.pop()
        if isinstance(node, str):
            in_tree.add(node)
        else:
            stack += [node["first"], node["second"]]
    assert in_tree == panels and {p.split("!")[0] for p in panels} == {"Image", "3D", "Plot", "RosOut"}


def test_foxglove_layout_of_an_unknown_trial_is_a_usage_error(tmp_path):
    import sys

    from sufia.store.store import Store

    Store.open(tmp_path / "s", create=True).close()
    result = subprocess.run([sys.executable, "-m", "sufia.cli", "foxglove-layout", "--trial", "nope",
                             "--store", str(tmp_path / "s")], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "nope" in result.stderr and result.stdout == ""


def test_layout_of_a_file_without_video_shows_the_perception_frames():
    from sufia.store.foxglove_layout import layout_for, named_topics

    topics = {"/camera/color/image_raw", "/camera/color/camera_info", "/scene/markers", "/rosout", "/tf", "/tf_static",
              "/PSM1/measured_cp", "/PSM1/jaw/measured_js", "/PSM1/measured_js"}
    layout = layout_for(topics)
    assert layout["configById"]["Image!endoscope"]["imageMode"]["imageTopic"] == "/camera/color/image_raw"
    assert named_topics(layout) <= topics
    assert "RosOut!log" not in layout_for(topics - {"/rosout"})["configById"]
