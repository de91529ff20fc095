"""TrialRecorder: the one writer of a trial file (a RecordSink).

Life cycle: ``with store.recorder(header, attachments) as rec: rec.emit(...); rec.finish(outcome)``.
Leaving the block by an exception (or without finish) still finishes the file, with outcome
"interrupted", so nothing emitted so far is lost. A SIGKILL loses at most the chunk in progress (and
with the writer thread, what it has not written yet): chunks are modest, the writer thread's
queue is bounded (store/write_queue.py), an LLM/code/event record is in the file when its emit returns, and the
recorder flushes after each and at least every ``flush_every_sim_s`` of simulated time. Flush points
depend only on the records (never on wall time), and one thread writes in submission order, so the
same records always give the same file, byte for byte (with or without the writer thread). Records that
do not flush are encoded when emitted and written a run at a time (``_hold``), the same bytes.

log_time is the trial's start (header.started_at, metadata ``sufia.clock``) plus sim time in ns,
made monotonic (a record stamped earlier than the previous one is logged at the previous time);
header stamps use the same clock. Records at the same time keep emission order in the file, and
the MCAP sequence field numbers messages in write order. Beside the records the recorder writes
the viewer channels of store/viewer.py (/tf_static, /rosout, /scene/markers; the video stream
through write_video_frame), which readers skip.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Literal

from mcap.writer import CompressionType

from sufia.records import CodeBlock, Event, LLMRequest, LLMResponse, ObjectPoses, RecordError, TrialHeader, TrialOutcome
from sufia.records import sim_time_ns as records_sim_time_ns
from sufia.store import signing
from sufia.store.chain import HashChain
from sufia.store.codecs import ChannelSpec, encode_messages, record_sim_time, ros_channel
from sufia.store.errors import RecorderError, StoreIOError, TrialExists
from sufia.store.file_seal import CHAIN_V2, AttachmentDigest, attachment_digest, seal
from sufia.store.ledger import trial_entry
from sufia.store.mcap_writer import TrialWriter
from sufia.store.reader import INTEGRITY_METADATA
from sufia.store.ros_channels import CLOCK_METADATA, VIEWER_PREFIX, clock_metadata, epoch_ns, optical_frame
from sufia.store.summarize import SummaryBuilder
from sufia.store.summary import TrialSummary
from sufia.store.video import COMPRESSED_IMAGE, VIDEO_TOPIC, compressed_image
from sufia.store.viewer import ViewerChannels
from sufia.store.write_queue import WriteQueue

if TYPE_CHECKING:
    from sufia.store.store import Store

log = logging.getLogger(__name__)
DEFAULT_CHUNK_SIZE = 512 * 1024
WRITER_THREAD_ENV = "SUFIA_RECORDER_THREAD"
FLUSH_AFTER = (LLMRequest, LLMResponse, CodeBlock, Event)
HELD_SLACK = 4096  # bytes of held records' viewer messages beside their MarkerArrays, at most (/rosout lines)
_MESSAGE_RECORD_BYTES = 31  # an MCAP message record beside its data: opcode, length, channel, sequence, two times
_VIDEO_FRAME = object()  # stands for a video frame among the held records (it has no record, and no viewer messages)
MEDIA_TYPES = {".xml": "application/xml", ".md": "text/markdown", ".json": "application/json", ".txt": "text/plain",
               ".toml": "application/toml", ".py": "text/x-python"}
MCAP_PROFILE = "sufia"
MCAP_LIBRARY = "sufia-store/1"  # fixed, so identical inputs give identical files


def sim_time_ns(sim_time_s: float) -> int:
    try:
        return records_sim_time_ns(sim_time_s)
    except RecordError as exc:
        raise RecorderError(str(exc)) from None


def writer_thread_default() -> bool:
    """Whether a recorder not told otherwise runs a writer thread: SUFIA_RECORDER_THREAD=1 or 0 when set;
    else where a core is free for it. The thread takes the chunks' compression and hashing (about a third
    of recording's CPU) off the simulator's thread, which pays only where another core is idle: on the
    shared 2-core machine, loaded by other jobs, it measured no faster (bench/record.py --overhead-only)."""
    setting = os.environ.get(WRITER_THREAD_ENV, "")
    if setting:
        return setting != "0"
    return _core_free()


def _core_free() -> bool:
    """Two or more CPUs for this process, the machine's load leaving one free, and not a batch worker (a
    worker pool or Ray task runs a trial per CPU already)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cpus = os.cpu_count() or 1
    if cpus < 2 or _batch_worker():
        return False
    try:
        load = os.getloadavg()[0]  # this process's own trials count about 1
    except (AttributeError, OSError):
        return True
    return load <= cpus - 0.5


def _batch_worker() -> bool:
    import multiprocessing

    if multiprocessing.parent_process() is not None:  # sufia.cli.workers' pool (trial run, replay, sweep)
        return True
    ray = sys.modules.get("ray")
    if ray is None:
        return False
    try:
        return bool(ray.is_initialized()) and ray.get_runtime_context().get_task_id() is not None
    except Exception:  # noqa: BLE001 - any Ray version or state that cannot say: count it as a worker
        return True


_FLUSHES_AFTER: dict[type, bool] = {}


def _flushes_after(cls: type) -> bool:
    """Whether emit flushes (and syncs) after a record of ``cls``, decided once a class: the isinstance
    checks against pydantic models are ABC checks, slow at the state rate."""
    known = _FLUSHES_AFTER.get(cls)
    if known is None:
        if issubclass(cls, TrialHeader):
            raise RecorderError("the TrialHeader is given to Store.recorder(), not emitted")
        if issubclass(cls, TrialOutcome):
            raise RecorderError("the TrialOutcome is given to finish(), not emitted")
        known = _FLUSHES_AFTER[cls] = issubclass(cls, FLUSH_AFTER)
    return known


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class _Run:
    """Held records whose channels are registered, as the flat lists TrialWriter.add_records and
    HashChain.update_records take (a list per record would be most of a run's allocations)."""

    __slots__ = ("channel_ids", "counts", "datas", "log_times", "size", "topics")

    def __init__(self) -> None:
        self.channel_ids: list[int] = []
        self.datas: list[bytes] = []
        self.topics: list[str] = []
        self.log_times: list[int] = []
        self.counts: list[int] = []
        self.size = 0

    def add(self, messages: list[tuple[ChannelSpec, bytes]], log_time: int,
            by_identity: dict[int, tuple[ChannelSpec, int]]) -> bool:
        """Add a record's messages, or False (nothing added) where one's channel is not registered yet."""
        for spec, _data in messages:
            known = by_identity.get(id(spec))  # specs are cached objects (see TrialRecorder._write_messages)
            if known is None or known[0] is not spec:
                return False
        for spec, data in messages:
            self.channel_ids.append(by_identity[id(spec)][1])
            self.datas.append(data)
            self.topics.append(spec.topic)
            self.size += len(data)
        self.log_times.append(log_time)
        self.counts.append(len(messages))
        return True


class TrialRecorder:
    def __init__(self, store: Store, header: TrialHeader, attachments: dict[str, bytes] | None = None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, flush_every_sim_s: float = 0.5, writer_thread: bool | None = None):
        if not isinstance(header, TrialHeader):
            raise RecorderError(f"recorder needs a TrialHeader, got {type(header).__name__}")
        attachments = dict(attachments or {})
        scene = attachments.get("scene.xml")
        if scene is not None and hashlib.sha256(scene).hexdigest() != header.scene_sha256:
            raise RecorderError(
                f"header.scene_sha256 {header.scene_sha256!r} does not match the attached scene.xml "
                f"(sha256 {hashlib.sha256(scene).hexdigest()})")
        self.store = store
        self.header = header
        self.trial_id = header.trial_id
        self.path = store.trial_file(header.trial_id)
        self.attachments = attachments
        self.chunk_size = chunk_size
        self.flush_every_ns = sim_time_ns(flush_every_sim_s)
        self.bytes_written = 0
        self._file: BinaryIO | None = None
        self._writer: TrialWriter | None = None
        self._channels: dict[ChannelSpec, int] = {}
        self._channel_by_identity: dict[int, tuple[ChannelSpec, int]] = {}
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._chain = HashChain(header.trial_id)
        self._attachment_digests: list[AttachmentDigest] = []
        self._io_error: StoreIOError | None = None
        self._builder = SummaryBuilder(header, str(self.path.relative_to(store.path)))
        self._last_log_time = 0  # sim ns; the file's log_time is epoch + this
        self.epoch_ns = epoch_ns(header)
        self._viewer = ViewerChannels()
        self._sequence = 0
        self._started = 0.0
        self._last_flush_ns = 0
        self._summary: TrialSummary | None = None
        self._lock = threading.Lock()  # emit may come from the planner's and the simulator's threads
        self.writer_thread = writer_thread_default() if writer_thread is None else writer_thread
        self._queue: WriteQueue | None = None  # the writer thread, between __enter__ and finish
        self._unchained: list[tuple[Any, tuple]] = []  # chain updates (method, arguments), with the next deferred chunk
        self._held: list[tuple[Any, int, list[tuple[ChannelSpec, bytes]]]] = []  # state records, encoded, not written
        self._held_bytes = 0  # their message records' bytes, with the viewer messages' estimated
        self._viewer_bytes = 0  # the largest viewer message record of an ObjectPoses so far (its MarkerArray)

    # ------------------------------------------------------------ life cycle
    def __enter__(self) -> TrialRecorder:
        if self._writer is not None or self._summary is not None:
            raise RecorderError(f"recorder of trial {self.trial_id!r} was already entered")
        self.store.require_writable(f"record trial {self.trial_id}")
        try:
            file = self._file = open(self.path, "xb")
        except FileExistsError:
            raise TrialExists(f"trial {self.trial_id!r} already has a file {self.path}") from None
        except OSError as exc:
            raise StoreIOError(self.path, exc) from exc
        except BaseException:
            # A Ctrl-C that arrives while the file is made is raised as open returns (the interpreter checks
            # for signals after each call), with the file made but no handle to it: list it as incomplete.
            if self.path.exists():
                self._index_incomplete()
            raise
        try:
            self._started = time.monotonic()
            self._writer = TrialWriter(file, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
            self._writer.start(profile=MCAP_PROFILE, library=MCAP_LIBRARY)
            for name, data in self.attachments.items():
                media_type = MEDIA_TYPES.get(Path(name).suffix, "application/octet-stream")
                self._writer.add_attachment(create_time=0, log_time=0, name=name, media_type=media_type, data=bytes(data))
                self._attachment_digests.append(attachment_digest(name, media_type, bytes(data)))
            if not self.header.imported:
                self._writer.add_metadata(CLOCK_METADATA, clock_metadata(self.epoch_ns))
            self._write(self.header)
            self._write_viewer(self._viewer.start(self.attachments, self.epoch_ns))
            self._flush()  # header and attachments reach the disk before anything else happens
            self.store.index.put_trial(self._builder.summary("incomplete", None),
                                       **self._builder.index_kwargs(None, 0, with_children=False))
            if self.writer_thread:
                self._queue = WriteQueue(f"sufia-record-{self.trial_id}")
                self._writer.defer = self._defer
        except OSError as exc:
            self._close_file()
            self._index_incomplete()
            raise StoreIOError(self.path, exc, f"trial {self.trial_id} left incomplete") from exc
        except BaseException:  # a Ctrl-C while the trial starts: __exit__ will not run
            self._close_file()
            self._index_incomplete()  # the file stays, and is listed as an incomplete trial (reindex refines it)
            raise
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, _tb: Any) -> Literal[False]:
        if self._io_error is not None:
            # The disk failed under this trial: nothing more can be written to it. The index row written
            # at the start says "incomplete", and reindex reads the file up to its last whole chunk.
            self._close_file()
            raise self._io_error from (exc if exc is not self._io_error else None)
        if self._summary is None and self._writer is not None:
            reason = f"{exc_type.__name__}: {exc}" if exc_type else "recorder closed without finish()"
            try:
                self.emit(Event(sim_time_s=self._last_log_time / 1e9, wall_time_s=self._wall(), event="interrupted",
                                message=reason))
                self.finish(self._interrupted_outcome(reason))
            except StoreIOError as io_error:
                if exc_type is None:
                    raise
                log.warning("%s", io_error)  # the caller's exception goes on; the file stays incomplete
            except Exception:
                if exc_type is None:
                    raise
                # The caller's exception is the one that matters; what was written stays readable.
                log.exception("could not finish interrupted trial %s; its file is left incomplete", self.trial_id)
            finally:
                self._close_file()
        return False  # never swallow the caller's exception

    def _interrupted_outcome(self, reason: str) -> TrialOutcome:
        b = self._builder
        errors = sum(1 for e in b.event_rows if e["event"] == "error")
        answered = sum(1 for r in b.llm_rows.values() if r.get("answered"))
        return TrialOutcome(sim_time_s=self._last_log_time / 1e9, wall_time_s=self._wall(), success=False,
                            outcome="interrupted", reason=reason, planning_steps=len(b.api_rows), llm_calls=answered,
                            errors=errors)

    # ------------------------------------------------------------ writing
    def emit(self, record: Any) -> None:
        """Write one record (any type of sufia.records except TrialHeader and TrialOutcome)."""
        if self._io_error is not None:  # every write after a failed one fails the same way
            raise self._io_error
        if self._writer is None:
            state = "finished" if self._summary is not None else "not entered (use `with store.recorder(...) as rec`)"
            raise RecorderError(f"recorder of trial {self.trial_id!r} is {state}; cannot emit {type(record).__name__}")
        flush = _flushes_after(type(record))  # also refuses a TrialHeader and a TrialOutcome
        with self._lock:
            if self._io_error is not None:
                raise self._io_error
            try:
                if flush:
                    self._write(record)
                else:
                    self._hold(record)
                if flush or self._last_log_time - self._last_flush_ns >= self.flush_every_ns:
                    self._flush()
                    if flush:  # an LLM turn, code block or event is in the file when emit returns, as before
                        self._sync()
            except OSError as exc:
                raise self._disk_failed(exc) from exc

    # The caller's thread encodes (so a record that cannot be written fails its own emit), frames the messages
    # into the chunk in progress and keeps the clock, the flush points and the summary; with a writer thread
    # (self._queue), a finished chunk's compression, every write to the file and the chain's hashing run there,
    # in order (TrialWriter.defer): the work that releases the GIL, so that it overlaps the simulator.
    def _write(self, record: Any) -> None:
        if self._held:
            self._write_held()
        sim_ns = max(sim_time_ns(record_sim_time(record)), self._last_log_time)
        log_time = self.epoch_ns + sim_ns
        messages = self._encode(record, log_time)
        self._write_record(record, messages, log_time)
        self._last_log_time = sim_ns
        self._builder.add(record, sim_ns)

    def _encode(self, record: Any, log_time: int) -> list[tuple[ChannelSpec, bytes]]:
        try:
            return encode_messages(record, log_time)  # all parts first: a record is written whole or not at all
        except RecorderError:
            raise
        except Exception as exc:  # noqa: BLE001 - pydantic, numpy and rosbags each raise their own
            raise RecorderError(f"cannot serialize {type(record).__name__} of trial {self.trial_id!r}: {exc}") from exc

    # A record that does not flush (the state-rate ArmState and ObjectPoses: most of a file's messages; checkpoints,
    # frames, API calls) is encoded when emitted, so that one that cannot be written fails its own emit, and held:
    # the records held since the last flush point are written at once (their viewer messages made together, the
    # MarkerArrays of a run in one numpy pass, their message records framed in one pass) at the next flush point,
    # before a record that flushes, and when they would fill the chunk in progress. The file is the same, byte
    # for byte, as writing each when emitted, and what a SIGKILL can lose is still the chunk in progress: held
    # records are part of it, and a chunk they fill is written by the emit that fills it (within the estimate
    # of their viewer messages' size: the largest MarkerArray so far, and HELD_SLACK for the rest).
    def _hold(self, record: Any) -> None:
        sim_ns = max(sim_time_ns(record_sim_time(record)), self._last_log_time)
        log_time = self.epoch_ns + sim_ns
        messages = self._encode(record, log_time)
        self._held.append((record, log_time, messages))
        size = self._viewer_bytes if type(record) is ObjectPoses else 0
        for _, data in messages:
            size += _MESSAGE_RECORD_BYTES + len(data)
        self._held_bytes += size
        self._last_log_time = sim_ns
        self._builder.add(record, sim_ns)
        if self._open_writer().chunk_bytes() + self._held_bytes + HELD_SLACK > self.chunk_size:
            self._write_held()

    def _write_held(self) -> None:
        """Write the held records and their viewer messages, in order; a record with a channel not yet registered
        goes one by one (its channel records come just before its first message)."""
        held, self._held, self._held_bytes = self._held, [], 0
        if not held:
            return
        handed = 0  # held[:handed] have gone to the writer; an interrupt (Ctrl-C) before then leaves the rest held
        try:
            viewer = self._viewer.held_messages([(record, log_time) for record, log_time, _ in held if record is not _VIDEO_FRAME])
            if len(viewer) < len(held):  # video frames among them: no viewer messages of their own
                made = iter(viewer)
                viewer = [[] if record is _VIDEO_FRAME else next(made) for record, _, _ in held]
            by_identity = self._channel_by_identity
            run = _Run()
            for i, ((_record, log_time, messages), extra) in enumerate(zip(held, viewer)):
                if extra:
                    messages = messages + extra
                    size = sum(_MESSAGE_RECORD_BYTES + len(data) for _, data in extra)
                    if size > self._viewer_bytes:
                        self._viewer_bytes = size
                if not run.add(messages, log_time, by_identity):
                    handed = i
                    self._write_run(run)
                    run = _Run()
                    handed = i + 1
                    self._write_one_by_one(messages, log_time)
            handed = len(held)
            self._write_run(run)
        except BaseException:
            # what had not reached the writer is held again, for finish (or the next flush point) to write: an
            # interrupt puts at risk only the records being written, as it does when each is written when emitted
            self._held = held[handed:] + self._held
            self._held_bytes = sum(_MESSAGE_RECORD_BYTES + len(data) for _, _, messages in self._held for _, data in messages)
            raise

    def _write_run(self, run: _Run) -> None:
        if not run.counts:
            return
        self._open_writer().add_records(run.channel_ids, run.datas, run.log_times, run.counts, self._sequence)
        if self._queue is None:
            self._chain.update_records(run.topics, run.datas, run.log_times, run.counts)
        else:
            self._unchained.append((self._chain.update_records, (run.topics, run.datas, run.log_times, run.counts)))
        self._sequence += len(run.datas)
        self.bytes_written += run.size

    def _write_record(self, record: Any, messages: list[tuple[ChannelSpec, bytes]], log_time: int) -> None:
        """A record's messages, then the viewer messages derived from it."""
        try:
            viewer = list(self._viewer.messages(record, log_time))
        except Exception:  # noqa: BLE001 - a viewer-only channel never stops a recording
            log.exception("no viewer messages for %s of trial %s", type(record).__name__, self.trial_id)
            viewer = []
        self._write_messages(messages + viewer if viewer else messages, log_time)

    def _write_messages(self, messages: list[tuple[ChannelSpec, bytes]], log_time: int) -> None:
        """Frame and chain messages that share ``log_time``: in one batch once their channels are known (the
        same bytes as one by one), else one by one, so that a new channel's record comes just before its
        first message."""
        writer = self._open_writer()
        by_identity = self._channel_by_identity
        framed, topics, datas = [], [], []
        size = 0
        for spec, data in messages:
            known = by_identity.get(id(spec))  # specs are cached objects: skip hashing the dataclass (and its schema)
            if known is None or known[0] is not spec:
                self._write_one_by_one(messages, log_time)
                return
            framed.append((known[1], data))
            topics.append(spec.topic)
            datas.append(data)
            size += len(data)
        writer.add_messages(framed, log_time, self._sequence)
        self._chain_messages(topics, log_time, datas)
        self._sequence += len(framed)
        self.bytes_written += size

    def _write_one_by_one(self, messages: list[tuple[ChannelSpec, bytes]], log_time: int) -> None:
        writer = self._open_writer()
        by_identity = self._channel_by_identity
        for spec, data in messages:
            known = by_identity.get(id(spec))
            channel_id = known[1] if known is not None and known[0] is spec else self._channel_id(spec)
            writer.add_message(channel_id, log_time, data, log_time, self._sequence)
            self._sequence += 1
            self.bytes_written += len(data)
        self._chain_messages([spec.topic for spec, _ in messages], log_time, [data for _, data in messages])

    def _chain_messages(self, topics: list[str], log_time: int, datas: list[bytes]) -> None:
        """Feed written messages to the hash chain: here, or with the next chunk on the writer thread."""
        if self._queue is None:
            self._chain.update_many(topics, log_time, datas)
        else:
            self._unchained.append((self._chain.update_many, (topics, log_time, datas)))

    def _defer(self, task: Any, *args: Any) -> None:
        """TrialWriter.defer: run ``task(*args)`` (a chunk's compression and writes) on the writer thread, after
        hashing the messages written since the last one into the chain."""
        unchained, self._unchained = self._unchained, []
        nbytes = len(args[0]) if args and isinstance(args[0], bytes) else 0
        self._on_writer_thread(lambda queue: queue.submit(self._run_deferred, unchained, task, args, nbytes=nbytes))

    def _run_deferred(self, unchained: list[tuple[Any, tuple]], task: Any, args: tuple) -> None:
        for update, update_args in unchained:
            update(*update_args)
        task(*args)

    def _write_viewer(self, messages: Any, log_time: int | None = None) -> None:
        if self._held:
            self._write_held()
        log_time = self.epoch_ns + self._last_log_time if log_time is None else log_time
        self._last_log_time = log_time - self.epoch_ns
        self._write_messages(list(messages), log_time)

    def _sync(self) -> None:
        """Wait for the writer thread; an error it met is raised here, as it would have been inline."""
        if self._queue is not None:
            self._on_writer_thread(lambda queue: queue.sync())

    def _on_writer_thread(self, call: Any) -> None:
        """``call(queue)``; an error the writer thread met comes back as the recorder's own."""
        queue = self._queue
        assert queue is not None
        try:
            call(queue)
        except BaseException as exc:
            if exc is not queue.failure:  # this thread's own (a KeyboardInterrupt while waiting): as it is
                raise
            raise self._writer_failed(exc) from exc

    def _writer_failed(self, exc: BaseException) -> BaseException:
        if isinstance(exc, OSError):
            return self._disk_failed(exc)
        if isinstance(exc, RecorderError):
            return exc
        return RecorderError(f"writing trial {self.trial_id!r} failed: {type(exc).__name__}: {exc}")

    def _stop_writer_thread(self) -> None:
        queue, self._queue = self._queue, None
        if queue is not None:
            queue.close()
            if self._writer is not None:
                self._writer.defer = None
            unchained, self._unchained = self._unchained, []
            for update, update_args in unchained:  # written since the last chunk went to the thread
                update(*update_args)

    def write_ros_message(self, topic: str, msgtype: str, cdr: bytes, log_time_ns: int, msgdef: str) -> None:
        """Write one CDR message that is not a sufia record (importers: a bag's topics as they are)."""
        if self._writer is None:
            raise RecorderError(f"recorder of trial {self.trial_id!r} is not open")
        if self._held:
            self._write_held()
        log_time = max(int(log_time_ns), self._last_log_time)
        spec = ChannelSpec(topic, msgtype, "ros2msg", msgdef.encode(), "cdr", "")
        self._write_messages([(spec, cdr)], log_time)
        self._last_log_time = log_time
        self._builder.add(None, log_time)
        if self._last_log_time - self._last_flush_ns >= self.flush_every_ns:
            self._flush()

    def write_video_frame(self, sim_time_s: float, camera_name: str, fmt: str, data: bytes) -> None:
        """One frame of the endoscope video stream (a viewer channel: not a record, never compared).
        A full disk fails it as it fails emit: the trial's StoreIOError, the file left incomplete."""
        with self._lock:
            if self._io_error is not None:
                raise self._io_error
            if self._writer is None:
                raise RecorderError(f"recorder of trial {self.trial_id!r} is not open")
            log_time = self.epoch_ns + max(sim_time_ns(sim_time_s), self._last_log_time)
            try:
                self._last_log_time = log_time - self.epoch_ns
                self._hold_video_frame(log_time, camera_name, fmt, data)
            except OSError as exc:
                raise self._disk_failed(exc) from exc

    def _hold_video_frame(self, log_time: int, camera_name: str, fmt: str, data: bytes) -> None:
        """Held with the state records (written with them, in order: the same file), rather than writing them
        first: a frame then no longer splits a flush interval's run in two (~1 ms of CPU a frame, in a trial)."""
        message = compressed_image(log_time, optical_frame(camera_name), fmt, data)
        self._held.append((_VIDEO_FRAME, log_time, [(ros_channel(VIDEO_TOPIC, COMPRESSED_IMAGE, VIEWER_PREFIX + "video"), message)]))
        self._held_bytes += _MESSAGE_RECORD_BYTES + len(message)
        if self._open_writer().chunk_bytes() + self._held_bytes + HELD_SLACK > self.chunk_size:
            self._write_held()

    def _channel_id(self, spec: ChannelSpec) -> int:
        channel_id = self._channels.get(spec)
        if channel_id is None:
            schema_key = (spec.schema_name, spec.schema_data)
            schema_id = self._schemas.get(schema_key)
            if schema_id is None:
                schema_id = self._open_writer().register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
                self._schemas[schema_key] = schema_id
            channel_id = self._open_writer().register_channel(spec.topic, spec.message_encoding, schema_id, spec.metadata)
            self._channels[spec] = channel_id
        self._channel_by_identity[id(spec)] = (spec, channel_id)  # the spec is kept alive, so its id stays its own
        return channel_id

    def _disk_failed(self, exc: OSError) -> StoreIOError:
        """Remember the first I/O error: the trial stays 'incomplete' and every later write fails the same way."""
        self._io_error = StoreIOError(self.path, exc, f"trial {self.trial_id} left incomplete")
        self._held, self._held_bytes = [], 0
        self._stop_writer_thread()
        self._writer = None
        self._close_file()
        self._index_incomplete()
        return self._io_error

    def _index_incomplete(self) -> None:
        """Best effort on a failing disk: the trial is listed as 'incomplete' (reindex refines it from the file)."""
        start = SummaryBuilder(self.header, self._builder.file)
        try:
            self.store.index.put_trial(start.summary("incomplete", None), **start.index_kwargs(None, 0, with_children=False))
        except Exception:  # noqa: BLE001 - the index may be on the same full disk; the file stays for reindex
            log.debug("could not index incomplete trial %s", self.trial_id, exc_info=True)

    def _open_writer(self) -> TrialWriter:
        if self._writer is None:  # emit() says why to its caller; this guards the internal writes
            raise RecorderError(f"recorder of trial {self.trial_id!r} is not open")
        return self._writer

    def _flush(self) -> None:
        if self._held:
            self._write_held()
        self._open_writer().flush()  # with a writer thread, the chunk is written there (TrialWriter.defer)
        self._last_flush_ns = self._last_log_time

    def _wall(self) -> float:
        return time.monotonic() - self._started

    def finish(self, outcome: TrialOutcome | None) -> TrialSummary:
        """Write the outcome, close the file, enter it in the ledger, index it; returns its index row.

        Only imported trials (header.imported) finish without an outcome."""
        with self._lock:
            if self._io_error is not None:
                raise self._io_error
            try:
                self._sync()
                self._stop_writer_thread()  # the outcome, the seal and the summary are written here
                return self._finish(outcome)
            except OSError as exc:
                raise self._disk_failed(exc) from exc

    def _finish(self, outcome: TrialOutcome | None) -> TrialSummary:
        if self._writer is None:
            raise RecorderError(f"recorder of trial {self.trial_id!r} is not open; finish() runs once, inside `with`")
        if outcome is None and not self.header.imported:
            raise RecorderError("finish() needs a TrialOutcome (only imported trials finish without one)")
        if outcome is not None and not isinstance(outcome, TrialOutcome):
            raise RecorderError(f"finish() needs a TrialOutcome, got {type(outcome).__name__}")
        if self._held:
            self._write_held()
        if outcome is not None:
            if outcome.wall_time_s == 0.0:
                outcome = outcome.model_copy(update={"wall_time_s": self._wall()})
            self._write(outcome)
        sealed = self.chain_head
        self._writer.add_metadata(INTEGRITY_METADATA, {
            "algorithm": CHAIN_V2, "chain_head": sealed, "message_chain_head": self._chain.head,
            "message_count": str(self._chain.count), "trial_id": self.trial_id,
            "attachments": json.dumps({a.name: a.sha256 for a in self._attachment_digests}, sort_keys=True),
        })
        self._writer.finish()
        self._close_file(raise_errors=True)
        sha = file_sha256(self.path)
        summary = self._builder.summary("complete", sha)
        # The ledger first: it is the anchor, and the index can always be rebuilt from the file.
        self.store.ledger_append(trial_entry(
            self.trial_id, summary.file, sha, CHAIN_V2, sealed, self._chain.count,
            {a.name: a.sha256 for a in self._attachment_digests}))
        self.store.index.put_trial(summary, **self._builder.index_kwargs(sealed, self._chain.count))
        signing.sign_if_configured(self.store, summary, sealed)
        self._summary = summary
        return summary

    def _close_file(self, raise_errors: bool = False) -> None:
        self._stop_writer_thread()
        self._writer = None
        if self._file is None or self._file.closed:
            return
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError:
            if raise_errors:
                raise
        finally:
            try:
                self._file.close()
            except OSError:  # a full disk fails the close's flush too; the descriptor is released anyway
                if raise_errors:
                    raise

    @property
    def chain_head(self) -> str:
        """The seal (file_seal.py) of what has been written so far: messages, count, attachments, trial id."""
        return seal(self.trial_id, self._chain.head, self._chain.count, self._attachment_digests)

    @property
    def summary(self) -> TrialSummary | None:
        return self._summary
