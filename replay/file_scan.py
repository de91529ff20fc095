"""A trial file's records in file order, as store.reader.iter_raw yields them, in about half the
time (a reference needle handover's file: 41 ms -> 23 ms of CPU, CRCs checked in both).

mcap's StreamReader parses every record field by field through a Python stream object, and that is
most of what reading a trial file costs. Here the file is read at once and the message records
inside each chunk (nearly all of a trial's records) are cut out with struct; the library's own
record classes parse the few others (chunk headers, schemas, channels, attachments, metadata,
footer). CRCs are checked as StreamReader(validate_crcs=True) checks them: each chunk's and the
data section's. Anything unexpected raises: the caller then reads the file with the store's reader.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Metadata, Schema
from mcap.stream_reader import CRCValidationError

from sufia.records.names import RECORD_KEY, canonical_record_key
from sufia.store.reader import RawMessage
from sufia.store.ros_channels import VIEWER_PREFIX

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


class ScanError(ValueError):
    """The file is not laid out as this scanner expects (the store's reader says what is wrong)."""


class _Channels:
    """What iter_raw knows of each channel: topic, schema name, message encoding, canonical record key."""

    def __init__(self, viewer: bool) -> None:
        self.viewer = viewer
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str, str, str | None]] = {}
        self.left_out: set[int] = set()

    def add(self, opcode: int, body: memoryview) -> None:
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(_stream(body))
            self.schemas[schema.id] = schema.name
        else:
            channel = Channel.read(_stream(body))
            key = channel.metadata.get(RECORD_KEY)
            self.channels[channel.id] = (channel.topic, self.schemas.get(channel.schema_id, ""),
                                         channel.message_encoding, canonical_record_key(key) if key else None)
            if not self.viewer and key and key.startswith(VIEWER_PREFIX):
                self.left_out.add(channel.id)

    def message(self, data: bytes, start: int, end: int) -> RawMessage | None:
        channel_id, _sequence, log_time, _publish = _MESSAGE_HEAD.unpack_from(data, start)
        if channel_id in self.left_out:
            return None
        topic, msgtype, encoding, key = self.channels[channel_id]
        return RawMessage(topic, msgtype, encoding, key, log_time, data[start + _MESSAGE_HEAD.size:end])


def _stream(body: memoryview) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def scan(path: Path, viewer: bool = True) -> Iterator[RawMessage | Attachment | Metadata | Footer]:
    """Messages, attachments, metadata and the footer, in file order. ``viewer=False`` leaves out the
    messages of the viewer channels (store/viewer.py: derived for viewers, never read back)."""
    data = Path(path).read_bytes()
    if data[:len(MAGIC)] != MAGIC:
        raise ScanError("no MCAP magic")
    view = memoryview(data)
    known = _Channels(viewer)
    offset = len(MAGIC)
    while True:
        opcode, length = _RECORD_HEAD.unpack_from(data, offset)
        start, end = offset + _RECORD_HEAD.size, offset + _RECORD_HEAD.size + length
        if end > len(data):
            raise ScanError(f"record at byte {offset} runs past the end of the file")
        body = view[start:end]
        if opcode == Opcode.CHUNK:
            yield from _chunk_messages(Chunk.read(_stream(body)), known)
        elif opcode == Opcode.MESSAGE:
            message = known.message(data, start, end)
            if message is not None:
                yield message
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            known.add(opcode, body)
        elif opcode == Opcode.ATTACHMENT:
            yield Attachment.read(_stream(body))
        elif opcode == Opcode.METADATA:
            yield Metadata.read(_stream(body))
        elif opcode == Opcode.DATA_END:
            data_end = DataEnd.read(_stream(body))
            if data_end.data_section_crc != 0 and data_end.data_section_crc != zlib.crc32(view[:offset]):
                raise CRCValidationError(data_end.data_section_crc, zlib.crc32(view[:offset]), data_end)
        elif opcode == Opcode.FOOTER:
            if data[end:end + len(MAGIC)] != MAGIC:
                raise ScanError("no MCAP magic after the footer")
            yield Footer.read(_stream(body))
            return
        offset = end


def _chunk_messages(chunk: Chunk, known: _Channels) -> Iterator[RawMessage]:
    if chunk.compression == "zstd":
        records = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        records = bytes(chunk.data)
    else:
        raise ScanError(f"chunk compression {chunk.compression!r}")
    if chunk.uncompressed_crc != 0 and zlib.crc32(records) != chunk.uncompressed_crc:
        raise CRCValidationError(chunk.uncompressed_crc, zlib.crc32(records), chunk)
    view = memoryview(records)
    offset, size = 0, len(records)
    while offset < size:
        opcode, length = _RECORD_HEAD.unpack_from(records, offset)
        start, end = offset + _RECORD_HEAD.size, offset + _RECORD_HEAD.size + length
        if end > size:
            raise ScanError("chunk record runs past the chunk")
        if opcode == Opcode.MESSAGE:
            message = known.message(records, start, end)
            if message is not None:
                yield message
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            known.add(opcode, view[start:end])
        offset = end
