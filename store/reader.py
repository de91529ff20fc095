"""Reads a trial file back: header, attachments, metadata and every record, in file order.

Reading is linear (mcap's StreamReader, CRCs validated), so a file whose recorder was killed
still yields every chunk that reached the disk; such a file comes back with ``complete=False``.
A CRC mismatch or a file without a readable header is a CorruptTrialFile naming the file.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, TypeVar

from mcap.records import Attachment, Channel, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from sufia.records import FORMAT_VERSION, Record, Topic, TrialHeader, TrialOutcome
from sufia.records.names import RECORD_KEY, SENSOR_KINDS, canonical_record_key, record_key_kind
from sufia.store.chain import HashChain
from sufia.store.codecs import RecordAssembler, RosMessage
from sufia.store.errors import CorruptTrialFile
from sufia.store.file_seal import CHAIN_V1, AttachmentDigest, attachment_digest, seal
from sufia.store.ros_channels import CLOCK_METADATA, read_epoch

INTEGRITY_METADATA = "sufia.integrity"
REPAIR_METADATA = "sufia.repair"  # written by `sufia store repair` into the file it rewrites
R = TypeVar("R")


@dataclass(frozen=True)
class RawMessage:
    """One message as stored: what the hash chain and the bag exporter work on."""

    topic: str
    msgtype: str
    message_encoding: str
    record_kind: str | None
    """The channel's record key in format 2 (``arm_state:js:PSM1``), whatever format wrote it; None for
    messages that are not sufia records."""
    log_time_ns: int
    data: bytes


@dataclass
class TrialFile:
    path: Path
    header: TrialHeader
    attachments: dict[str, bytes]
    records: list[Record | RosMessage]
    """Every record, deserialized to the types of sufia.records, in file (= emission) order (and, for
    imported bags, their other topics as RosMessage)."""
    log_times_ns: list[int]
    """Sim time (log_time less the clock epoch) of the last message of each record (same length as records)."""
    metadata: dict[str, dict[str, str]]
    outcome: TrialOutcome | None
    complete: bool
    """True when the recorder finished the file (footer and integrity metadata present)."""
    problem: str | None
    """Why the file is incomplete, e.g. where reading stopped."""
    message_count: int
    chain_head: str
    """Recomputed from what was read: the seal (file_seal.py) of a v2 file, the message chain head of a v1 file."""
    topic_counts: dict[str, int] = field(default_factory=dict)
    message_chain_head: str = ""
    """Hash chain head over the messages alone."""
    attachment_digests: list[AttachmentDigest] = field(default_factory=list)
    """Every attachment in file order (name, media type, sha256)."""
    trailing_bytes: int = 0
    """Bytes after the MCAP footer's closing magic: never written by the recorder, an integrity error."""

    @property
    def chain_algorithm(self) -> str:
        return self.metadata.get(INTEGRITY_METADATA, {}).get("algorithm", "")

    @property
    def trial_id(self) -> str:
        return self.header.trial_id

    @property
    def status(self) -> str:
        """The index status the file itself implies: complete, repaired (by `store repair`) or incomplete."""
        if self.complete:
            return "complete"
        return "repaired" if REPAIR_METADATA in self.metadata else "incomplete"

    def records_of(self, cls: type[R]) -> list[R]:
        """The records of one type, in emission order: ``trial.records_of(ApiCall)`` is a list[ApiCall]."""
        return [r for r in self.records if isinstance(r, cls)]


def iter_raw(stream: BinaryIO) -> Iterator[RawMessage | Attachment | Metadata | Footer]:
    """Messages, attachments and metadata in file order; raises where the file stops making sense."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    keys: dict[int, str | None] = {}  # channel id -> canonical record key
    for record in StreamReader(stream, validate_crcs=True).records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            key = record.metadata.get(RECORD_KEY)
            keys[record.id] = canonical_record_key(key) if key else None
        elif isinstance(record, Message):
            channel = channels[record.channel_id]
            schema = schemas.get(channel.schema_id)
            yield RawMessage(channel.topic, schema.name if schema else "", channel.message_encoding,
                             keys[record.channel_id], record.log_time, bytes(record.data))
        elif isinstance(record, (Attachment, Metadata, Footer)):
            yield record
        elif isinstance(record, DataEnd):
            continue


def read_trial_file(path: Path, require_complete: bool = False, sensors: bool = True) -> TrialFile:
    """Read a whole trial file. ``sensors=False`` skips decoding robot, camera, tf and sim-state messages
    (they are still hash-chained and counted): much faster for reports that need only the JSON records."""
    path = Path(path)
    if not path.is_file():
        raise CorruptTrialFile(path, "no such file")
    assembler = RecordAssembler()
    header: TrialHeader | None = None
    chain: HashChain | None = None
    attachments: dict[str, bytes] = {}
    metadata: dict[str, dict[str, str]] = {}
    records: list[Record | RosMessage] = []
    log_times: list[int] = []
    topic_counts: dict[str, int] = {}
    footer = False
    digests: list[AttachmentDigest] = []
    trailing = 0
    problem: str | None = None
    count = 0
    size = path.stat().st_size
    stream = open(path, "rb")  # noqa: SIM115 - the except clauses below read its position; finally closes it
    try:
        for item in iter_raw(stream):
            if isinstance(item, Attachment):
                attachments[item.name] = bytes(item.data)
                digests.append(attachment_digest(item.name, item.media_type, attachments[item.name]))
            elif isinstance(item, Metadata):
                metadata[item.name] = dict(item.metadata)
                if item.name == CLOCK_METADATA:
                    assembler.epoch_ns = read_epoch(metadata[item.name])
            elif isinstance(item, Footer):
                footer = True
            else:
                if header is None or chain is None:  # set together, at the first message
                    header = _read_header(path, item)
                    chain = HashChain(header.trial_id)
                chain.update(item.topic, item.log_time_ns, item.data)
                count += 1
                topic_counts[item.topic] = topic_counts.get(item.topic, 0) + 1
                if not sensors and (item.record_kind is None or record_key_kind(item.record_kind) in SENSOR_KINDS):
                    continue
                record = assembler.feed(item.record_kind, item.topic, item.msgtype, item.message_encoding,
                                        item.log_time_ns, item.data)
                if record is not None:
                    records.append(record)
                    log_times.append(item.log_time_ns - assembler.epoch_ns)
        if footer:
            trailing = size - stream.tell()
    except CRCValidationError as exc:
        raise CorruptTrialFile(path, f"CRC mismatch after {count} messages ({exc})") from exc
    except CorruptTrialFile:
        raise
    except Exception as exc:  # noqa: BLE001 - mcap, zstd and struct errors all say "unreadable from here"
        # A file cut short (recorder killed, copy interrupted) fails in a partial record at its very end;
        # anything failing earlier is damage in the middle of the file.
        if stream.tell() < size:
            raise CorruptTrialFile(path, f"unreadable record at byte {stream.tell()} of {size}, after {count} "
                                         f"messages ({type(exc).__name__}: {exc})") from exc
        problem = f"file ends in a partial record after {count} messages ({type(exc).__name__}: {exc})"
    finally:
        stream.close()
    if header is None or chain is None:
        raise CorruptTrialFile(path, problem or "no trial header message")
    outcome = next((r for r in reversed(records) if isinstance(r, TrialOutcome)), None)
    complete = footer and INTEGRITY_METADATA in metadata
    if not complete and problem is None:
        repair = metadata.get(REPAIR_METADATA)
        problem = (f"repaired by `sufia store repair`: the recorder did not finish; {repair.get('messages')} messages "
                   f"survived (original sha256 {repair.get('original_sha256')})") if repair else \
            "file has no footer: the recorder did not finish"
    if require_complete and not complete:
        raise CorruptTrialFile(path, problem or "file has no footer: the recorder did not finish")
    algorithm = metadata.get(INTEGRITY_METADATA, {}).get("algorithm")
    # A v1 file (sufia 0.1.0) is identified by its chain alone; anything newer, finished or not, is sealed.
    head = chain.head if algorithm == CHAIN_V1 else seal(header.trial_id, chain.head, count, digests)
    return TrialFile(path, header, attachments, records, log_times, metadata, outcome, complete, problem,
                     count, head, topic_counts, chain.head, digests, trailing)


def _read_header(path: Path, message: RawMessage) -> TrialHeader:
    if message.topic != Topic.TRIAL:
        raise CorruptTrialFile(path, f"first message is on {message.topic!r}, not {Topic.TRIAL!r}: not a sufia trial file")
    header = TrialHeader.model_validate_json(message.data)
    if header.version > FORMAT_VERSION:
        raise CorruptTrialFile(path, f"file format version {header.version} is newer than this sufia reads ({FORMAT_VERSION})")
    return header
