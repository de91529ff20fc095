"""Repair: rewrite an incomplete trial file (recorder killed) as a complete MCAP with summary and indexes.

Like ``mcap recover`` and ``ros2 bag reindex``: read the file linearly (CRCs checked), keep every
schema, channel, message, attachment and metadata record up to where the file stops making sense,
and write them again with mcap's Writer, which adds chunk indexes, statistics and the summary, so
seeking readers (Foxglove, ``mcap cat``) see every surviving message. The rewritten file carries
metadata ``sufia.repair`` (what was repaired, from which file), the index marks the trial
``repaired``, and the original bytes stay beside it as ``<id>.mcap.incomplete``.

The trial itself stays what it was: it has no outcome, and its hash chain covers exactly the
messages that survived (same topics, log times and bytes, so the chain head is unchanged).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from sufia.errors import UsageError
from sufia.store.errors import CorruptTrialFile
from sufia.store.reader import REPAIR_METADATA
from sufia.store.recorder import DEFAULT_CHUNK_SIZE, MCAP_LIBRARY, MCAP_PROFILE, file_sha256

BACKUP_SUFFIX = ".mcap.incomplete"


@dataclass(frozen=True)
class RepairReport:
    trial_id: str
    messages: int
    attachments: int
    stopped: str
    original_sha256: str
    backup: str

    def as_dict(self) -> dict:
        return {"trial_id": self.trial_id, "messages": self.messages, "attachments": self.attachments,
                "stopped": self.stopped, "original_sha256": self.original_sha256, "backup": self.backup,
                "status": "repaired"}


def _surviving_records(path: Path) -> tuple[list, str]:
    """Every whole record up to the first one that cannot be read, and why reading stopped."""
    records = []
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                records.append(record)
        except Exception as exc:  # noqa: BLE001 - a cut file ends in whatever mcap/zstd/struct raise
            return records, f"{type(exc).__name__}: {exc}"
    return records, "end of file without a footer"


def repair_trial(store, trial_id: str) -> RepairReport:
    store.get(trial_id)  # unknown id -> TrialNotFound
    path = store.trial_file(trial_id)
    if not path.is_file():
        raise CorruptTrialFile(path, f"trial {trial_id!r} is indexed but its file is missing")
    trial = store.read_trial(trial_id, sensors=False)
    if trial.complete:
        raise UsageError(f"trial {trial_id!r} is complete; nothing to repair")
    if REPAIR_METADATA in trial.metadata:
        raise UsageError(f"trial {trial_id!r} was repaired already ({trial.metadata[REPAIR_METADATA]['original_sha256']})")
    records, stopped = _surviving_records(path)
    original_sha = file_sha256(path)
    tmp = path.with_suffix(".mcap.repairing")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    messages = attachments = 0
    with open(tmp, "wb") as out:
        writer = Writer(out, chunk_size=DEFAULT_CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start(profile=MCAP_PROFILE, library=MCAP_LIBRARY)
        for record in records:
            if isinstance(record, Schema):
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                channel_ids[record.id] = writer.register_channel(record.topic, record.message_encoding,
                                                                 schema_ids.get(record.schema_id, 0), record.metadata)
            elif isinstance(record, Message):
                writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                                   publish_time=record.publish_time, sequence=record.sequence)
                messages += 1
            elif isinstance(record, Attachment):
                writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
                attachments += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
        writer.add_metadata(REPAIR_METADATA, {"original_sha256": original_sha, "original_bytes": str(path.stat().st_size),
                                              "messages": str(messages), "stopped": stopped[:500]})
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    backup = path.with_name(path.name[: -len(".mcap")] + BACKUP_SUFFIX)
    os.replace(path, backup)
    os.replace(tmp, path)
    store.index_file(store.read_trial(trial_id))
    return RepairReport(trial_id, messages, attachments, stopped, original_sha, str(backup.relative_to(store.path)))
