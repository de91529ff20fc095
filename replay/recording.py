"""The recording an exact replay is compared with: the trial file read once, its JSON records
decoded, its sensor records (arm states, object poses, camera frames) kept as the messages they
were written as and decoded only where a comparison needs them.

Decoding every sensor message (and hashing it into the file's chain) is most of what reading a
trial file costs, and an identical replay needs none of it: a replayed sensor record whose own
encoding is byte for byte the recorded messages (compare.py) holds the same values. Files this
fast path does not read as it expects (cut short, damaged, from another trial) are read by the
store's reader instead, which decodes everything and says what is wrong, as it always did.

The state-rate streams (each arm's states, the object poses: most of a file's messages) are cut out
of the chunks into one column per channel (file_scan.scan_columns) and grouped into records by
index, checked to be in the order the recorder writes them; the other messages are grouped one by
one, as RecordAssembler.feed groups them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from operator import itemgetter
from pathlib import Path
from typing import Any, TypeVar

from mcap.records import Attachment, Footer, Metadata

from sufia.records import FORMAT_VERSION, Kind, Topic, TrialHeader
from sufia.records.names import record_key_kind
from sufia.replay.file_scan import Column, ScannedFile, scan, scan_columns
from sufia.store.codecs import RecordAssembler
from sufia.store.reader import INTEGRITY_METADATA, RawMessage
from sufia.store.ros_channels import CLOCK_METADATA, VIEWER_PREFIX, read_epoch

R = TypeVar("R")
_FRAME_PARTS = frozenset({"color", "depth", "segmentation", "camera_info"})
_ARM_PARTS = ("js", "cp", "jaw")  # an ArmState's messages, in the order they are written
_STATE_RATE_KINDS = frozenset({Kind.ARM_STATE, Kind.OBJECT_POSES})
VIDEO_KEY = VIEWER_PREFIX + "video"  # the recorder's endoscope video channel (store/video.py)


@dataclass
class LazyRecord:
    """A recorded sensor record as its messages, in the order they were written; ``record`` decodes it."""

    stream: str
    messages: tuple[RawMessage, ...]
    epoch_ns: int

    @cached_property
    def record(self) -> Any:
        """The record, decoded as the store's reader decodes it (a fresh assembler fed its messages)."""
        assembler = RecordAssembler(self.epoch_ns)
        record = None
        for m in self.messages:
            record = _decode(assembler, m)
        return record


def decoded(entry: Any) -> Any:
    """A recorded record, decoded if it was kept as messages."""
    return entry.record if isinstance(entry, LazyRecord) else entry


@dataclass
class RecordedColumns(Sequence[LazyRecord]):
    """A state-rate stream (an arm's states, or the object poses) as its messages, one column per part of
    its records: record i is message i of each column. Item i is that record as a LazyRecord."""

    stream: str
    keys: tuple[str, ...]
    """Each part's record key, in the order a record's messages are written."""
    channels: tuple[tuple[str, str, str], ...]
    """Each part's topic, schema name and message encoding."""
    parts: tuple[Column, ...]
    epoch_ns: int

    def __post_init__(self) -> None:
        self.size = len(self.parts[0])  # the columns are complete once read

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, index: int) -> LazyRecord:  # type: ignore[override]  # no slices
        return LazyRecord(self.stream, tuple(
            RawMessage(topic, msgtype, encoding, key, part[index][1], part[index][2])
            for (topic, msgtype, encoding), key, part in zip(self.channels, self.keys, self.parts)), self.epoch_ns)

    def positions(self) -> list[int]:
        """Where each record is in the file's message order (at its last message, where the reader completes it)."""
        return [position for position, _, _ in self.parts[-1]]


@dataclass
class Recording:
    """What an exact or counterfactual replay needs of a trial file."""

    header: TrialHeader
    attachments: dict[str, bytes]
    ordered: list[tuple[int, Any]]
    """The records not in ``columns``, in file (= emission) order, each with its position in the file's
    messages: JSON records decoded, camera frames as LazyRecord (decoded ones where the file was read by
    the store's reader, which leaves ``columns`` empty)."""
    columns: dict[str, RecordedColumns] = field(default_factory=dict)
    """The state-rate streams, by stream name (compare.stream_of)."""
    video: list[tuple[int, bytes]] = field(default_factory=list)
    """The endoscope video's messages (log time, CDR of sensor_msgs/CompressedImage), in order; none where
    the file was read by the store's reader (or has no video)."""
    epoch_ns: int = 0
    """The recording's clock: log times are this plus sim time in ns."""

    @cached_property
    def records(self) -> list[Any]:
        """Every record in file (= emission) order, those of ``columns`` as LazyRecord."""
        entries = list(self.ordered)
        for column in self.columns.values():
            entries.extend(zip(column.positions(), column))
        entries.sort(key=itemgetter(0))
        return [record for _, record in entries]

    def records_of(self, cls: type[R]) -> list[R]:
        """The decoded records of one type (a JSON record type), in emission order."""
        return [r for _, r in self.ordered if isinstance(r, cls)]


def read_recording(store, trial_id: str) -> Recording:
    """The recording of ``trial_id``: read here when the file is complete and well formed, else by
    ``store.read_trial`` (which raises CorruptTrialFile, or reads what a cut-short file holds)."""
    try:
        recording = read_complete_file(store.trial_file(trial_id))
    except Exception:  # noqa: BLE001 - whatever is wrong, the store's reader says it in its own words
        recording = None
    if recording is None or recording.header.trial_id != trial_id:
        trial = store.read_trial(trial_id)
        return Recording(trial.header, trial.attachments, list(enumerate(trial.records)))
    return recording


def read_complete_file(path: Path) -> Recording | None:
    """One pass over the file; None where it is not a complete trial file this reader expects.

    The state-rate channels' messages are cut out into columns and grouped into records by index;
    where their order is not the one the recorder writes (each arm's parts in turn, after the clock),
    the file is read again message by message, as RecordAssembler.feed groups them."""
    scanned = scan_columns(path, viewer=False,
                           columnar=lambda key: record_key_kind(key) in _STATE_RATE_KINDS or key == VIDEO_KEY)
    video = _video(scanned)  # viewer data, not records: the columns below are the records'
    recording = _read_items(scanned.items)
    if recording is None:
        return None
    clock = _clock(scanned)
    recording.epoch_ns = read_epoch(dict(clock.metadata)) if clock is not None else 0
    recording.video = video
    if not scanned.columns:
        return recording
    columns = _columns(scanned, recording)
    if columns is None:
        one_by_one = _read_items(list(enumerate(scan(path, viewer=False))))
        if one_by_one is not None:
            one_by_one.epoch_ns, one_by_one.video = recording.epoch_ns, video
        return one_by_one
    recording.columns = columns
    return recording


def _video(scanned: ScannedFile) -> list[tuple[int, bytes]]:
    """The video channel's messages, taken out of ``scanned.columns`` (empty unless there is one such channel)."""
    ids = [i for i in scanned.columns if scanned.channels[i][3] == VIDEO_KEY]
    messages = [scanned.columns.pop(i) for i in ids]
    return [(log_time, data) for _, log_time, data in messages[0]] if len(messages) == 1 else []


def _read_items(items: list[tuple[int, Any]]) -> Recording | None:
    """The recording of a file's items (each with its position), or None where they are not a complete file."""
    json_decoder = RecordAssembler()  # fed JSON messages only, so it never holds parts of a record
    header: TrialHeader | None = None
    attachments: dict[str, bytes] = {}
    ordered: list[tuple[int, Any]] = []
    arm_parts: dict[str, dict[str, RawMessage]] = {}
    frame_parts: dict[str, RawMessage] = {}
    sealed = footer = False
    for position, item in items:
        if isinstance(item, Attachment):
            attachments[item.name] = bytes(item.data)
        elif isinstance(item, Metadata):
            if item.name == CLOCK_METADATA:
                json_decoder.epoch_ns = read_epoch(dict(item.metadata))
            sealed = sealed or item.name == INTEGRITY_METADATA
        elif isinstance(item, Footer):
            footer = True
        elif header is None:
            if item.topic != Topic.TRIAL:
                return None
            header = TrialHeader.model_validate_json(item.data)
            if header.version > FORMAT_VERSION:
                return None
            ordered.append((position, header))
        else:
            record = _add(item, json_decoder, arm_parts, frame_parts)
            if record is not None:
                ordered.append((position, record))
    if header is None or not (sealed and footer):  # cut short or unsealed: the store's reader says how
        return None
    return Recording(header, attachments, ordered)


def _columns(scanned: ScannedFile, recording: Recording) -> dict[str, RecordedColumns] | None:
    """The state-rate streams of ``scanned``; None where grouping its columns by index would not give the
    records the reader gives message by message."""
    by_key: dict[str, int] = {}
    for channel_id in scanned.columns:
        key = scanned.channels[channel_id][3]
        assert key is not None
        if key in by_key:  # two channels of one record part: their messages interleave
            return None
        by_key[key] = channel_id
    clocks = [position for position, item in scanned.items if isinstance(item, Metadata) and item.name == CLOCK_METADATA]
    if len(clocks) > 1:
        return None
    header_position = recording.ordered[0][0]  # the reader takes the first message for the header
    first = min((column[0][0] for column in scanned.columns.values() if column), default=None)
    if first is not None and (first < header_position or (clocks and first < clocks[0])):
        return None
    epoch_ns = recording.epoch_ns

    def stream(name: str, keys: tuple[str, ...]) -> RecordedColumns:
        ids = [by_key[key] for key in keys]
        return RecordedColumns(name, keys, tuple(scanned.channels[i][:3] for i in ids),
                               tuple(scanned.columns[i] for i in ids), epoch_ns)

    columns: dict[str, RecordedColumns] = {}
    arms: dict[str, set[str]] = {}
    for key in by_key:
        if record_key_kind(key) == Kind.OBJECT_POSES:
            if key != Kind.OBJECT_POSES:
                return None
            columns[Kind.OBJECT_POSES] = stream(Kind.OBJECT_POSES, (key,))
        else:
            _, part, arm = key.split(":", 2)
            arms.setdefault(arm, set()).add(part)
    for arm, parts in arms.items():
        if parts != set(_ARM_PARTS):
            return None
        column = stream(f"{Kind.ARM_STATE}/{arm}", tuple(f"{Kind.ARM_STATE}:{part}:{arm}" for part in _ARM_PARTS))
        if not _in_turn(column.parts):
            return None
        columns[column.stream] = column
    return columns


def _clock(scanned: ScannedFile) -> Metadata | None:
    return next((item for _, item in scanned.items if isinstance(item, Metadata) and item.name == CLOCK_METADATA), None)


def _in_turn(parts: tuple[Column, ...]) -> bool:
    """Whether the columns' messages come in turn (part 0, 1, 2 of record 0, then of record 1, ...)."""
    if len({len(part) for part in parts}) != 1:
        return False
    previous = -1
    for messages in zip(*parts):
        for position, _, _ in messages:
            if position <= previous:
                return False
            previous = position
    return True


def _add(message: RawMessage, json_decoder: RecordAssembler, arm_parts: dict[str, dict[str, RawMessage]],
         frame_parts: dict[str, RawMessage]) -> Any:
    """The record that ``message`` completes (None while one is partial), grouped as RecordAssembler.feed groups them."""
    key = message.record_kind
    kind = record_key_kind(key) if key else None
    epoch = json_decoder.epoch_ns
    if kind == Kind.OBJECT_POSES:
        return LazyRecord(Kind.OBJECT_POSES, (message,), epoch)
    if kind == Kind.ARM_STATE:
        assert key is not None
        _, part, arm = key.split(":", 2)
        parts = arm_parts.setdefault(arm, {})
        parts[part] = message
        if part == "jaw" and {"js", "cp"} <= parts.keys():
            del arm_parts[arm]
            return LazyRecord(f"{Kind.ARM_STATE}/{arm}", (parts["js"], parts["cp"], parts["jaw"]), epoch)
        return None
    if kind == Kind.CAMERA_FRAME:
        assert key is not None
        frame_parts[key.split(":", 1)[1]] = message
        return None
    if kind == Kind.CAMERA_META and frame_parts:
        parts = dict(frame_parts)
        frame_parts.clear()
        if parts.keys() >= _FRAME_PARTS:
            return LazyRecord(Kind.CAMERA_FRAME, (*parts.values(), message), epoch)
        return _decode(json_decoder, message)  # as the assembler does: a meta without all its images is a CameraMeta record
    return _decode(json_decoder, message)


def _decode(decoder: RecordAssembler, m: RawMessage) -> Any:
    return decoder.feed(m.record_kind, m.topic, m.msgtype, m.message_encoding, m.log_time_ns, m.data)
