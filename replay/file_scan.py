"""A trial file's records in file order, as store.reader.iter_raw yields them, in about half the
time (a reference needle handover's file: 41 ms -> 23 ms of CPU, CRCs checked in both).

mcap's StreamReader parses every record field by field through a Python stream object, and that is
most of what reading a trial file costs. Here the file is read at once and the message records
inside each chunk (nearly all of a trial's records) are cut out with struct; the library's own
record classes parse the few others (schemas, channels, attachments, metadata, footer; chunk
headers are cut out with struct too). CRCs are checked as StreamReader(validate_crcs=True) checks them: each chunk's and the
data section's. Anything unexpected raises: the caller then reads the file with the store's reader.

scan_columns keeps the messages of the channels it is asked for (the state-rate ones) apart, as
(position, log time, data) per channel, without a RawMessage each; the schema and channel records
each chunk repeats are parsed once.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, DataEnd, Footer, Metadata, Schema
from mcap.stream_reader import CRCValidationError

from sufia.records.names import RECORD_KEY, canonical_record_key
from sufia.store.reader import RawMessage
from sufia.store.ros_channels import VIEWER_PREFIX

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start and end time, uncompressed size and CRC, compression's length
_U64 = struct.Struct("<Q")


class ScanError(ValueError):
    """The file is not laid out as this scanner expects (the store's reader says what is wrong)."""


Item = RawMessage | Attachment | Metadata | Footer
Column = list[tuple[int, int, bytes]]
"""A columnar channel's messages: (position in the file's message order, log time, data)."""


@dataclass
class ScannedFile:
    """A trial file's items in file order (``items``: each with its position, the number of messages
    before it), but for the messages of the channels asked for as columns (``columns``: by channel)."""

    items: list[tuple[int, Item]] = field(default_factory=list)
    columns: dict[int, Column] = field(default_factory=dict)
    channels: dict[int, tuple[str, str, str, str | None]] = field(default_factory=dict)
    """Each channel's topic, schema name, message encoding and canonical record key."""


class _Channels:
    """What iter_raw knows of each channel: topic, schema name, message encoding, canonical record key."""

    def __init__(self, viewer: bool, columnar: Callable[[str], bool] | None, scanned: ScannedFile) -> None:
        self.viewer = viewer
        self.columnar = columnar
        self.schemas: dict[int, str] = {}
        self.channels = scanned.channels
        self.columns = scanned.columns
        self.left_out: set[int] = set()
        self.seen: set[tuple[int, bytes]] = set()
        self.decompressor = zstandard.ZstdDecompressor()

    def add(self, opcode: int, body: memoryview) -> None:
        record = (opcode, bytes(body))
        if record in self.seen:  # each chunk repeats the schemas and channels its messages use
            return
        self.seen.add(record)
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(_stream(body))
            self.schemas[schema.id] = schema.name
        else:
            channel = Channel.read(_stream(body))
            key = channel.metadata.get(RECORD_KEY)
            canonical = canonical_record_key(key) if key else None
            self.channels[channel.id] = (channel.topic, self.schemas.get(channel.schema_id, ""),
                                         channel.message_encoding, canonical)
            if canonical is not None and self.columnar is not None and self.columnar(canonical):
                self.columns.setdefault(channel.id, [])  # a chunk may repeat the channel record
            elif not self.viewer and key and key.startswith(VIEWER_PREFIX):
                self.left_out.add(channel.id)


def _stream(body: memoryview) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def scan(path: Path, viewer: bool = True) -> Iterator[Item]:
    """Messages, attachments, metadata and the footer, in file order. ``viewer=False`` leaves out the
    messages of the viewer channels (store/viewer.py: derived for viewers, never read back)."""
    for _position, item in scan_columns(path, viewer).items:
        yield item


def scan_columns(path: Path, viewer: bool = True, columnar: Callable[[str], bool] | None = None) -> ScannedFile:
    """The file as scan() reads it, the messages of each channel whose canonical record key ``columnar``
    accepts kept apart, in columns (the state-rate channels: most of a file's messages, each cut out
    here and nothing more; a viewer channel too, if asked for, even with ``viewer=False``)."""
    data = Path(path).read_bytes()
    if data[:len(MAGIC)] != MAGIC:
        raise ScanError("no MCAP magic")
    view = memoryview(data)
    scanned = ScannedFile()
    known = _Channels(viewer, columnar, scanned)
    items = scanned.items
    position = 0  # messages so far
    offset = len(MAGIC)
    while True:
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        start, end = offset + _RECORD_HEAD.size, offset + _RECORD_HEAD.size + length
        if end > len(data):
            raise ScanError(f"record at byte {offset} runs past the end of the file")
        body = view[start:end]
        if opcode == Opcode.CHUNK:
            position = _chunk_messages(body, known, items, position)
        elif opcode == Opcode.MESSAGE:
            position = _messages(data, start, end, known, items, position)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            known.add(opcode, body)
        elif opcode == Opcode.ATTACHMENT:
            items.append((position, Attachment.read(_stream(body))))
        elif opcode == Opcode.METADATA:
            items.append((position, Metadata.read(_stream(body))))
        elif opcode == Opcode.DATA_END:
            data_end = DataEnd.read(_stream(body))
            if data_end.data_section_crc != 0 and data_end.data_section_crc != zlib.crc32(view[:offset]):
                raise CRCValidationError(data_end.data_section_crc, zlib.crc32(view[:offset]), data_end)
        elif opcode == Opcode.FOOTER:
            if data[end:end + len(MAGIC)] != MAGIC:
                raise ScanError("no MCAP magic after the footer")
            items.append((position, Footer.read(_stream(body))))
            return scanned
        offset = end


def _chunk_messages(body: memoryview, known: _Channels, items: list[tuple[int, Item]], position: int) -> int:
    """The records of one Chunk record's body (its header parsed with struct, as mcap's Chunk.read reads it)."""
    _start, _end, uncompressed_size, uncompressed_crc, name_length = _CHUNK_HEAD.unpack_from(body, 0)
    at = _CHUNK_HEAD.size + name_length
    compression = bytes(body[_CHUNK_HEAD.size:at]).decode()
    (length,) = _U64.unpack_from(body, at)
    at += _U64.size
    if at + length > len(body):
        raise ScanError("chunk records run past the chunk record")
    data = body[at:at + length]
    if compression == "zstd":
        records = known.decompressor.decompress(data, max_output_size=uncompressed_size)
    elif compression == "":
        records = bytes(data)
    else:
        raise ScanError(f"chunk compression {compression!r}")
    if uncompressed_crc != 0 and zlib.crc32(records) != uncompressed_crc:
        raise ScanError(f"chunk CRC {zlib.crc32(records):#x}, its record says {uncompressed_crc:#x}")
    view = memoryview(records)
    offset, size = 0, len(records)
    # The loop over a file's messages: _messages inlined, names bound locally.
    read_record, read_message, columns, left_out = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from, known.columns, known.left_out
    head, message_head, message_opcode = _RECORD_HEAD.size, _MESSAGE_HEAD.size, int(Opcode.MESSAGE)
    while offset < size:
        opcode, length = read_record(records, offset)
        start = offset + head
        end = start + length
        if end > size:
            raise ScanError("chunk record runs past the chunk")
        if opcode == message_opcode:
            channel_id, _sequence, log_time, _publish = read_message(records, start)
            column = columns.get(channel_id)
            if column is not None:
                column.append((position, log_time, records[start + message_head:end]))
            elif channel_id not in left_out:
                topic, msgtype, encoding, key = known.channels[channel_id]
                items.append((position, RawMessage(topic, msgtype, encoding, key, log_time, records[start + message_head:end])))
            position += 1
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            known.add(opcode, view[start:end])
        offset = end
    return position


def _messages(data: bytes, start: int, end: int, known: _Channels, items: list[tuple[int, Item]], position: int) -> int:
    """One message record: into its column, or the items (unless left out); the next position."""
    channel_id, _sequence, log_time, _publish = _MESSAGE_HEAD.unpack_from(data, start)
    column = known.columns.get(channel_id)
    if column is not None:
        column.append((position, log_time, data[start + _MESSAGE_HEAD.size:end]))
    elif channel_id not in known.left_out:
        topic, msgtype, encoding, key = known.channels[channel_id]
        items.append((position, RawMessage(topic, msgtype, encoding, key, log_time, data[start + _MESSAGE_HEAD.size:end])))
    return position + 1
