"""The recording an exact replay is compared with: the trial file read once, its JSON records
decoded, its sensor records (arm states, object poses, camera frames) kept as the messages they
were written as and decoded only where a comparison needs them.

Decoding every sensor message (and hashing it into the file's chain) is most of what reading a
trial file costs, and an identical replay needs none of it: a replayed sensor record whose own
encoding is byte for byte the recorded messages (compare.py) holds the same values. Files this
fast path does not read as it expects (cut short, damaged, from another trial) are read by the
store's reader instead, which decodes everything and says what is wrong, as it always did.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar

from mcap.records import Attachment, Footer, Metadata

from sufia.records import FORMAT_VERSION, Kind, Topic, TrialHeader
from sufia.records.names import record_key_kind
from sufia.replay.file_scan import scan
from sufia.store.codecs import RecordAssembler
from sufia.store.reader import INTEGRITY_METADATA, RawMessage
from sufia.store.ros_channels import CLOCK_METADATA, read_epoch

R = TypeVar("R")
_FRAME_PARTS = frozenset({"color", "depth", "segmentation", "camera_info"})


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
class Recording:
    """What an exact or counterfactual replay needs of a trial file."""

    header: TrialHeader
    attachments: dict[str, bytes]
    records: list[Any]
    """Every record in file (= emission) order: JSON records decoded, sensor records as LazyRecord
    (decoded ones where the file was read by the store's reader)."""

    def records_of(self, cls: type[R]) -> list[R]:
        """The decoded records of one type (a JSON record type), in emission order."""
        return [r for r in self.records if isinstance(r, cls)]


def read_recording(store, trial_id: str) -> Recording:
    """The recording of ``trial_id``: read here when the file is complete and well formed, else by
    ``store.read_trial`` (which raises CorruptTrialFile, or reads what a cut-short file holds)."""
    try:
        recording = read_complete_file(store.trial_file(trial_id))
    except Exception:  # noqa: BLE001 - whatever is wrong, the store's reader says it in its own words
        recording = None
    if recording is None or recording.header.trial_id != trial_id:
        trial = store.read_trial(trial_id)
        return Recording(trial.header, trial.attachments, list(trial.records))
    return recording


def read_complete_file(path: Path) -> Recording | None:
    """One pass over the file; None where it is not a complete trial file this reader expects."""
    json_decoder = RecordAssembler()  # fed JSON messages only, so it never holds parts of a record
    header: TrialHeader | None = None
    attachments: dict[str, bytes] = {}
    records: list[Any] = []
    arm_parts: dict[str, dict[str, RawMessage]] = {}
    frame_parts: dict[str, RawMessage] = {}
    sealed = footer = False
    for item in scan(path, viewer=False):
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
            records.append(header)
        else:
            _add(item, records, json_decoder, arm_parts, frame_parts)
    if header is None or not (sealed and footer):  # cut short or unsealed: the store's reader says how
        return None
    return Recording(header, attachments, records)


def _add(message: RawMessage, records: list[Any], json_decoder: RecordAssembler,
         arm_parts: dict[str, dict[str, RawMessage]], frame_parts: dict[str, RawMessage]) -> None:
    """One message into ``records``, grouped into records as RecordAssembler.feed groups them."""
    key = message.record_kind
    kind = record_key_kind(key) if key else None
    epoch = json_decoder.epoch_ns
    if kind == Kind.OBJECT_POSES:
        records.append(LazyRecord(Kind.OBJECT_POSES, (message,), epoch))
    elif kind == Kind.ARM_STATE:
        assert key is not None
        _, part, arm = key.split(":", 2)
        parts = arm_parts.setdefault(arm, {})
        parts[part] = message
        if part == "jaw" and {"js", "cp"} <= parts.keys():
            del arm_parts[arm]
            records.append(LazyRecord(f"{Kind.ARM_STATE}/{arm}", (parts["js"], parts["cp"], parts["jaw"]), epoch))
    elif kind == Kind.CAMERA_FRAME:
        assert key is not None
        frame_parts[key.split(":", 1)[1]] = message
    elif kind == Kind.CAMERA_META and frame_parts:
        parts = dict(frame_parts)
        frame_parts.clear()
        if parts.keys() >= _FRAME_PARTS:
            records.append(LazyRecord(Kind.CAMERA_FRAME, (*parts.values(), message), epoch))
        else:  # as the assembler does: a meta without all its images is a CameraMeta record
            records.append(_decode(json_decoder, message))
    else:
        record = _decode(json_decoder, message)
        if record is not None:
            records.append(record)


def _decode(decoder: RecordAssembler, m: RawMessage) -> Any:
    return decoder.feed(m.record_kind, m.topic, m.msgtype, m.message_encoding, m.log_time_ns, m.data)
