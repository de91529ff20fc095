"""The recorder's speed-ups write the same bytes: TrialWriter against mcap's Writer, the writer thread
against writing inline, cached marker rows against fresh ones; and the writer thread keeps order,
its bound, and the first error, which surfaces in the caller's thread."""

from __future__ import annotations

import hashlib
import io
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer

from sufia.store.mcap_writer import TrialWriter
from sufia.store.store import Store
from sufia.store.synthetic import SCENE_XML, StreamConfig, make_header, make_outcome, record_stream
from sufia.store.write_queue import WriteQueue


def _started_writer(writer_class, chunk_size: int):
    """(output, writer, the ids of its three channels /topic0-2): a started file the tests write into."""
    out = io.BytesIO()
    writer = writer_class(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    writer.start(profile="sufia", library="test")
    schema = writer.register_schema("s", "jsonschema", b"{}")
    return out, writer, [writer.register_channel(f"/topic{i}", "json", schema, {"k": str(i)}) for i in range(3)]


def _write_mcap(writer_class, messages, chunk_size: int) -> bytes:
    out, writer, channels = _started_writer(writer_class, chunk_size)
    for n, (channel, log_time, data) in enumerate(messages):
        writer.add_message(channels[channel], log_time, data, publish_time=log_time + 1, sequence=n)
        if n % 37 == 36:
            writer.flush()
    writer.finish()
    return out.getvalue()


def test_trial_writer_writes_what_mcaps_writer_writes():
    rng = np.random.default_rng(7)
    # out-of-order times, empty and large payloads, chunks ended by size and by flush
    messages = [(int(rng.integers(3)), int(rng.integers(10**9, 10**9 + 10**6)), rng.bytes(int(rng.integers(0, 3000))))
                for _ in range(400)] + [(0, 5, b""), (2, 10**12, b"x" * 70_000)]
    for chunk_size in (4096, 1 << 20):
        reference = _write_mcap(Writer, messages, chunk_size)
        assert _write_mcap(TrialWriter, messages, chunk_size) == reference
    assert TrialWriter(io.BytesIO(), chunk_size=1024).fast  # the fast path is the one compared


def _batches(messages):
    """(start, end) of each run of consecutive messages at one log time."""
    n = 0
    while n < len(messages):
        end = n + 1
        while end < len(messages) and messages[end][1] == messages[n][1]:
            end += 1
        yield n, end
        n = end


def _random_groups(seed: int, groups: int) -> list[tuple[int, int, bytes]]:
    """(channel, log time, data): groups of 1-5 messages at one time on random channels; times go back now
    and then."""
    rng = np.random.default_rng(seed)
    messages = []
    for _ in range(groups):
        log_time = int(rng.integers(10**9, 10**9 + 10**6))
        messages += [(int(rng.integers(3)), log_time, rng.bytes(int(rng.integers(0, 2500))))
                     for _ in range(int(rng.integers(1, 6)))]
    return messages


def _write_mcap_in_batches(messages, chunk_size: int) -> bytes:
    """What _write_mcap writes, through add_messages: consecutive messages at one log time form a batch."""
    out, writer, channels = _started_writer(TrialWriter, chunk_size)
    for n, end in _batches(messages):
        writer.add_messages([(channels[channel], data) for channel, _, data in messages[n:end]], messages[n][1], n)
        if end % 5 == 0:
            writer.flush()
    writer.finish()
    return out.getvalue()


def test_trial_writer_batches_write_what_mcaps_writer_writes_message_by_message():
    messages = _random_groups(seed=8, groups=150)
    messages += [(0, 5, b""), (1, 5, b"x" * 70_000), (2, 5, b"y")]  # a batch that ends a chunk part-way
    for chunk_size in (4096, 1 << 20):
        reference = _write_mcap_batched_reference(messages, chunk_size)
        assert _write_mcap_in_batches(messages, chunk_size) == reference


def _write_mcap_in_record_runs(messages, chunk_size: int) -> bytes:
    """What _write_mcap_in_batches writes, through add_records: the batches between flushes in one call."""
    out, writer, channels = _started_writer(TrialWriter, chunk_size)
    run: tuple[list, list, list, list] = ([], [], [], [])
    first = 0
    for n, end in _batches(messages):
        if not run[3]:
            first = n
        run[0].extend(channels[channel] for channel, _, _ in messages[n:end])
        run[1].extend(data for _, _, data in messages[n:end])
        run[2].append(messages[n][1])
        run[3].append(end - n)
        if end % 5 == 0:
            writer.add_records(*run, first)
            run = ([], [], [], [])
            writer.flush()
    writer.add_records(*run, first)
    writer.finish()
    return out.getvalue()


def test_trial_writer_runs_of_records_write_what_mcaps_writer_writes_message_by_message():
    messages = _random_groups(seed=9, groups=300)
    messages += [(0, 5, b""), (1, 5, b"x" * 70_000), (2, 5, b"y"), (0, 6, b"z" * 9000)]  # records that end chunks
    for chunk_size in (4096, 1 << 20):
        reference = _write_mcap_batched_reference(messages, chunk_size)
        assert _write_mcap_in_record_runs(messages, chunk_size) == reference


def _write_mcap_batched_reference(messages, chunk_size: int) -> bytes:
    """mcap's Writer, message by message, flushed where _write_mcap_in_batches flushes."""
    out, writer, channels = _started_writer(Writer, chunk_size)
    for n, end in _batches(messages):
        for k in range(n, end):
            channel, log_time, data = messages[k]
            writer.add_message(channels[channel], log_time, data, publish_time=log_time, sequence=k)
        if end % 5 == 0:
            writer.flush()
    writer.finish()
    return out.getvalue()


def _record(store: Store, trial_id: str, writer_thread: bool) -> bytes:
    records = list(record_stream(StreamConfig(duration_s=1.5, resolution=64), seed=3))
    with store.recorder(make_header(trial_id), {"scene.xml": SCENE_XML}, writer_thread=writer_thread) as rec:
        for n, record in enumerate(records):
            rec.emit(record)
            if n % 25 == 0:
                rec.write_video_frame(record.frame.sim_time_s if hasattr(record, "frame") else record.sim_time_s,
                                      "endoscope", "jpeg", bytes([n % 256]) * 300)
        rec.finish(make_outcome(records, 1.5))
    return (store.path / store.get(trial_id).file).read_bytes()


def test_the_writer_thread_writes_the_bytes_written_inline(tmp_path):
    threaded = _record(Store.open(tmp_path / "a", create=True), "same", writer_thread=True)
    inline = _record(Store.open(tmp_path / "b", create=True), "same", writer_thread=False)
    assert hashlib.sha256(threaded).hexdigest() == hashlib.sha256(inline).hexdigest()



@pytest.mark.parametrize("writer_thread", [False, True])
def test_held_video_frames_keep_their_place_in_the_file(tmp_path, writer_thread):
    """Video frames are held with the state records (store/recorder.py) instead of making them be written
    first: each frame must still come, in the file, after every message of the records emitted before it
    and before every message of those emitted after it, and none may be left out at finish."""
    from mcap.reader import make_reader

    store = Store.open(tmp_path / "s", create=True)
    data = _record(store, "frames", writer_thread)
    order = [(channel.topic, message.log_time)
             for _schema, channel, message in make_reader(io.BytesIO(data)).iter_messages(log_time_order=False)]
    frames = [i for i, (topic, _t) in enumerate(order) if topic == "/camera/video/compressed"]
    assert len(frames) == len(range(0, len(list(record_stream(StreamConfig(duration_s=1.5, resolution=64), seed=3))), 25))
    for i in frames:
        frame_time = order[i][1]
        assert all(t <= frame_time for _topic, t in order[:i]) and all(t >= frame_time for _topic, t in order[i + 1:])


def test_write_queue_runs_in_order_within_its_bound_and_keeps_the_first_error():
    ran: list[int] = []
    pending_seen: list[int] = []
    queue = WriteQueue("test", max_items=4)

    def slow(n: int) -> None:
        time.sleep(0.002)
        ran.append(n)

    for n in range(30):
        queue.submit(slow, n)
        pending_seen.append(n + 1 - len(ran))
    queue.sync()
    assert ran == list(range(30)) and max(pending_seen) <= 5  # the producer waited instead of running ahead

    def fail() -> None:
        raise OSError(28, "No space left on device")

    queue.submit(fail)
    queue.submit(ran.append, 99)  # after the failure: skipped
    with pytest.raises(OSError, match="No space left"):
        queue.sync()
    with pytest.raises(OSError, match="No space left"):
        queue.submit(ran.append, 100)
    queue.close()
    assert 99 not in ran and 100 not in ran
    assert not any(t.name == "test" for t in threading.enumerate())


def test_an_io_error_on_the_writer_thread_fails_the_next_emit_and_keeps_the_trial_incomplete(tmp_path):
    """A real write error (the file size limit, EFBIG) inside the writer thread: emit raises the trial's
    StoreIOError naming the file, later emits raise the same, and the index lists the trial as incomplete."""
    script = textwrap.dedent(f"""
        import resource, signal
        from pathlib import Path
        from sufia.store.errors import StoreIOError
        from sufia.store.store import Store
        from sufia.store.synthetic import SCENE_XML, StreamConfig, make_header, record_stream
        store = Store.open(Path({str(tmp_path / "s")!r}), create=True)
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))
        errors = []
        try:
            with store.recorder(make_header("big"), {{"scene.xml": SCENE_XML}}, writer_thread=True) as rec:
                for record in record_stream(StreamConfig(duration_s=3.0, resolution=256), seed=1):
                    try:
                        rec.emit(record)
                    except StoreIOError as exc:
                        errors.append(str(exc))
                        if len(errors) == 2:
                            raise
        except StoreIOError as exc:
            print("raised:", exc)
        print("same:", len(errors) == 2 and errors[0] == errors[1])
        print("status:", store.get("big").status)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = dict(line.split(": ", 1) for line in done.stdout.splitlines())
    assert "big.mcap" in lines["raised"] and "File too large" in lines["raised"], done.stdout
    assert lines["same"] == "True" and lines["status"] == "incomplete", done.stdout


def test_marker_rows_kept_for_an_object_at_rest_are_the_rows_computed_afresh():
    pytest.importorskip("mujoco")
    import mujoco

    from sufia.store.markers import SceneMarkers

    xml = b"""<mujoco><worldbody><geom type='plane' size='1 1 0.1'/>
      <body name='needle' pos='0 0 0.1'><freejoint/><geom type='capsule' size='0.001 0.01' pos='0.01 0 0'/>
        <geom type='box' size='0.002 0.002 0.002' pos='0 0.01 0' euler='0 0 30'/></body></worldbody></mujoco>"""
    attachments = {"scene.xml": xml, "scene_objects.json": b'{"needle": "needle"}'}
    model = mujoco.MjModel.from_xml_string(xml.decode())
    rng = np.random.default_rng(5)

    def pose():
        q = rng.normal(size=4)
        return rng.normal(size=3) * 0.01, q / np.linalg.norm(q)

    def tip(markers, arm_pose, jaw):
        markers.arm_state("PSM1", arm_pose[0], arm_pose[1], jaw)

    a, b, arm = pose(), pose(), pose()
    kept = SceneMarkers.from_scene(model, attachments)
    sequence = [(a, 0.3), (a, 0.3), (b, 0.3), (a, 0.5), (a, 0.5)]  # at rest, moved, back, jaw opened
    for n, (object_pose, jaw) in enumerate(sequence):
        tip(kept, arm, jaw)
        fresh = SceneMarkers.from_scene(model, attachments)
        tip(fresh, arm, jaw)
        poses = {"needle": object_pose}
        assert kept.message(10**18 + n, poses) == fresh.message(10**18 + n, poses), n


def test_a_chunk_that_held_state_records_fill_reaches_the_file_before_the_next_flush_point(tmp_path):
    """Held records (recorder._hold) are written when they would fill the chunk in progress: with no flush point
    for 100 s of sim time, the file grows while state records are emitted, as it does writing each at once."""
    records = [r for r in record_stream(StreamConfig(duration_s=3.0, frame_rate_hz=0.0, resolution=32), seed=2)
               if type(r).__name__ in ("ArmState", "ObjectPoses")]
    with Store.open(tmp_path / "s", create=True) as store:
        with store.recorder(make_header("held"), {"scene.xml": SCENE_XML}, chunk_size=16 * 1024,
                            flush_every_sim_s=100.0, writer_thread=False) as rec:
            start = rec.path.stat().st_size
            sizes = []
            for record in records:
                rec.emit(record)
                sizes.append(rec.path.stat().st_size)
            rec.finish(make_outcome(records, 3.0))
    assert sizes[-1] > start and len(set(sizes)) > 3  # chunk after chunk, not all at the end


def test_a_held_record_whose_markers_fail_loses_only_its_own(tmp_path):
    """A zero quaternion fails a MarkerArray (as _unit divides by its norm): the held run is redone record by
    record, and only that ObjectPoses goes without markers, as when each record was written on its own."""
    from dataclasses import replace

    from mcap.reader import make_reader

    from sufia.records import ObjectPoses

    records = list(record_stream(StreamConfig(duration_s=1.0, frame_rate_hz=0.0, resolution=32), seed=4))
    poses_at = [n for n, r in enumerate(records) if isinstance(r, ObjectPoses)]
    bad = records[poses_at[7]]
    records[poses_at[7]] = replace(bad, poses={**bad.poses, "needle": (bad.poses["needle"][0], np.zeros(4))})
    xml = (b"<mujoco><worldbody><geom type='plane' size='1 1 0.1'/><body name='needle' pos='0 0 0.1'><freejoint/>"
           b"<geom type='capsule' size='0.001 0.01'/></body></worldbody></mujoco>")
    header = make_header("bad-pose").model_copy(update={"scene_sha256": hashlib.sha256(xml).hexdigest()})
    attachments = {"scene.xml": xml, "scene_objects.json": b'{"needle": "needle"}'}
    with Store.open(tmp_path / "s", create=True) as store:
        with store.recorder(header, attachments, writer_thread=False) as rec:
            for record in records:
                rec.emit(record)
            rec.finish(make_outcome(records, 1.0))
        with open(rec.path, "rb") as f:
            topics = [channel.topic for _, channel, _ in make_reader(f).iter_messages()]
    assert topics.count("/tf") == len(poses_at) and topics.count("/scene/markers") == len(poses_at) - 1


def _default_in_a_pool_worker() -> bool:
    from sufia.store.recorder import writer_thread_default

    return writer_thread_default()


def test_the_writer_thread_default_follows_the_environment_and_is_off_in_a_batch_worker(monkeypatch):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from sufia.store.recorder import WRITER_THREAD_ENV, writer_thread_default

    monkeypatch.setenv(WRITER_THREAD_ENV, "1")
    assert writer_thread_default()
    monkeypatch.setenv(WRITER_THREAD_ENV, "0")
    assert not writer_thread_default()
    monkeypatch.delenv(WRITER_THREAD_ENV)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        assert pool.submit(_default_in_a_pool_worker).result(timeout=120) is False  # a worker per core already


def test_an_interrupt_while_held_records_are_written_loses_none_of_them(tmp_path, monkeypatch):
    """A Ctrl-C that lands while a held run's markers are made (most of writing a run): the records not yet
    handed to the writer stay held, and the interrupted trial's file has every record emitted up to the emit
    that raised, as when each record was written when emitted."""
    from mcap.reader import make_reader

    from sufia.records import ObjectPoses
    from sufia.store.viewer import ViewerChannels

    records = list(record_stream(StreamConfig(duration_s=2.0, frame_rate_hz=0.0, resolution=32), seed=5))
    original, calls = ViewerChannels.held_messages, []

    def interrupted_once(self, held):
        calls.append(len(held))
        if len(calls) == 1:
            raise KeyboardInterrupt
        return original(self, held)

    monkeypatch.setattr(ViewerChannels, "held_messages", interrupted_once)
    emitted = 0
    with Store.open(tmp_path / "s", create=True) as store:
        with pytest.raises(KeyboardInterrupt):
            with store.recorder(make_header("ctrl-c"), {"scene.xml": SCENE_XML}, writer_thread=False) as rec:
                for record in records:
                    emitted += 1
                    rec.emit(record)
        assert store.get("ctrl-c").outcome == "interrupted"
        with open(rec.path, "rb") as f:
            topics = [channel.topic for _, channel, _ in make_reader(f).iter_messages()]
    assert calls[0] > 1 and emitted < len(records)  # a run was being written, mid-trial
    assert topics.count("/tf") == sum(isinstance(r, ObjectPoses) for r in records[:emitted])
