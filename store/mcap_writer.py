"""TrialWriter: mcap's Writer with its two per-message costs made cheap, writing the same bytes.

mcap's ``add_message`` builds a Message dataclass and writes it through five small ``struct.pack``
calls, and each chunk is compressed by ``zstandard.compress``, which sets up a fresh compression
context (most of the cost for the recorder's small chunks). Here a message is one ``struct.pack`` of
its fixed fields into the chunk buffer, and one ZstdCompressor at mcap's level is reused. The file
is byte for byte what ``mcap.writer.Writer`` writes (tests/test_store_mcap_writer.py compares them).

It reaches into the Writer's private state (name-mangled ``_Writer__*``), so the mcap version is
pinned to the 1.x line whose layout this mirrors; on any other layout it falls back to the base
class's methods (``fast`` is False).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from itertools import chain
from typing import Any

from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

try:
    import zstandard
except ImportError:  # pragma: no cover - mcap itself then refuses ZSTD
    zstandard = None  # type: ignore[assignment]

_MESSAGE_OPCODE = 0x05
_MESSAGE_INDEX_OPCODE = 0x07
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, byte length of the entries
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log_time, publish_time
_MESSAGE_FIXED = 2 + 4 + 8 + 8
ZSTD_LEVEL = 3  # zstandard.compress's default, which mcap's Writer uses
_PRIVATE = ("_Writer__statistics", "_Writer__chunk_builder", "_Writer__chunk_size", "_Writer__compression",
            "_Writer__enable_crcs", "_Writer__index_types", "_Writer__record_builder", "_Writer__stream",
            "_Writer__chunk_indices")


class TrialWriter(Writer):
    def __init__(self, output: Any, *, chunk_size: int, compression: CompressionType = CompressionType.ZSTD) -> None:
        super().__init__(output, chunk_size=chunk_size, compression=compression)
        builder = getattr(self, "_Writer__chunk_builder", None)
        self.fast = (all(hasattr(self, name) for name in _PRIVATE) and builder is not None
                     and hasattr(getattr(builder, "record_writer", None), "_buffer")
                     and compression in (CompressionType.ZSTD, CompressionType.NONE)
                     and (compression != CompressionType.ZSTD or zstandard is not None))
        self._compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL) if zstandard is not None else None
        # Set by the recorder while its writer thread runs: ``defer(task, *args)`` runs a finished chunk's
        # compression and every write to the stream there, in order (the framing stays on the caller).
        self.defer: Callable[..., None] | None = None

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        if not self.fast:
            super().add_message(channel_id, log_time, data, publish_time, sequence)
            return
        stats = self._Writer__statistics  # type: ignore[attr-defined]
        chunk = self._Writer__chunk_builder  # type: ignore[attr-defined]
        _widen_time_ranges(stats, chunk, log_time)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        buffer = chunk.record_writer._buffer
        offset = buffer.tell()
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, offset))
        chunk.num_messages += 1
        buffer.write(_MESSAGE_HEAD.pack(_MESSAGE_OPCODE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                                        publish_time))
        buffer.write(data)
        if buffer.tell() > self._Writer__chunk_size:  # type: ignore[attr-defined]
            self._Writer__finalize_chunk()

    def add_messages(self, messages: list[tuple[int, bytes]], log_time: int, first_sequence: int) -> None:
        """``add_message(channel_id, log_time, data, log_time, first_sequence + i)`` for each (channel_id, data)
        in order; the messages of one record, which share a log time: a run of one record (add_records)."""
        self.add_records([channel_id for channel_id, _ in messages], [data for _, data in messages], [log_time],
                         [len(messages)], first_sequence)

    def add_records(self, channel_ids: list[int], datas: list[bytes], log_times: list[int], counts: list[int],
                    first_sequence: int) -> None:
        """``add_message(channel_id, log_times[i], data, log_times[i], sequence)`` for each record of a run, its
        messages the next ``counts[i]`` of (channel_ids, datas), the sequence numbers going on from
        ``first_sequence``: the same bytes, the records between chunk ends in one write. A record that would end
        the chunk in progress goes message by message through add_message, which ends it where mcap's Writer
        would."""
        sequence = first_sequence
        if not self.fast:
            at = 0
            for log_time, count in zip(log_times, counts):
                for k in range(at, at + count):
                    super().add_message(channel_ids[k], log_time, datas[k], log_time, sequence)
                    sequence += 1
                at += count
            return
        stats = self._Writer__statistics  # type: ignore[attr-defined]
        chunk = self._Writer__chunk_builder  # type: ignore[attr-defined]
        limit = self._Writer__chunk_size  # type: ignore[attr-defined]
        buffer = chunk.record_writer._buffer
        offset = buffer.tell()
        counts_by_channel, pack = stats.channel_message_counts, _MESSAGE_HEAD.pack
        parts: list[bytes] = []
        at = 0
        for log_time, count in zip(log_times, counts):
            end = at + count
            size = (9 + _MESSAGE_FIXED) * count
            for k in range(at, end):
                size += len(datas[k])
            if offset + size > limit:  # this record ends the chunk: as add_messages does, message by message
                buffer.write(b"".join(parts))
                parts = []
                for k in range(at, end):
                    self.add_message(channel_ids[k], log_time, datas[k], log_time, sequence)
                    sequence += 1
                chunk = self._Writer__chunk_builder  # type: ignore[attr-defined]
                buffer = chunk.record_writer._buffer
                offset = buffer.tell()
                at = end
                continue
            _widen_time_ranges(stats, chunk, log_time)
            stats.message_count += count
            chunk.num_messages += count
            indices = chunk.message_indices
            for k in range(at, end):
                channel_id, data = channel_ids[k], datas[k]
                counts_by_channel[channel_id] += 1
                index = indices.get(channel_id)
                if index is None:
                    index = indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
                index.records.append((log_time, offset))
                parts += (pack(_MESSAGE_OPCODE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time, log_time), data)
                offset += 9 + _MESSAGE_FIXED + len(data)
                sequence += 1
            at = end
        buffer.write(b"".join(parts))

    def chunk_bytes(self) -> int:
        """Bytes of messages in the chunk in progress (0 where this writer cannot tell)."""
        if not self.fast:
            return 0
        return self._Writer__chunk_builder.record_writer._buffer.tell()  # type: ignore[attr-defined]

    def _Writer__finalize_chunk(self) -> None:
        """mcap's __finalize_chunk (1.x), with the reused compressor; the chunk's compression and writes
        run through ``defer`` when it is set (the recorder's writer thread), else here."""
        if not self.fast:
            Writer._Writer__finalize_chunk(self)  # type: ignore[attr-defined]
            return
        builder = self._Writer__chunk_builder  # type: ignore[attr-defined]
        if not builder or builder.num_messages == 0:
            return
        self._Writer__statistics.chunk_count += 1  # type: ignore[attr-defined]
        chunk = (builder.end(), builder.message_start_time, builder.message_end_time, builder.message_indices)
        # ChunkBuilder.reset, with a new index dict (the old one goes with the chunk) and end()'s new buffer kept
        builder.message_indices = {}
        builder.message_start_time = builder.message_end_time = builder.num_messages = 0
        if self.defer is None:
            self._write_chunk(*chunk)
        else:
            self.defer(self._write_chunk, *chunk)

    def flush(self) -> None:
        if self.defer is None or not self.fast:
            super().flush()
            return
        self._Writer__finalize_chunk()
        self.defer(self._flush_stream)

    def _flush_stream(self) -> None:
        self._Writer__flush()  # type: ignore[attr-defined]
        self._Writer__stream.flush()  # type: ignore[attr-defined]

    def _write_chunk(self, chunk_data: bytes, message_start_time: int, message_end_time: int,
                     message_indices: dict[int, MessageIndex]) -> None:
        """The second half of mcap's __finalize_chunk: compress, then the Chunk, its message indexes and
        its ChunkIndex (the zstd, crc and file writes release the GIL)."""
        if self._Writer__compression == CompressionType.ZSTD:  # type: ignore[attr-defined]
            compression, compressed = "zstd", self._compressor.compress(chunk_data)
        else:
            compression, compressed = "", chunk_data
        chunk_record = Chunk(compression=compression, data=compressed, message_start_time=message_start_time,
                             message_end_time=message_end_time,
                             uncompressed_crc=zlib.crc32(chunk_data) if self._Writer__enable_crcs else 0,  # type: ignore[attr-defined]
                             uncompressed_size=len(chunk_data))
        records, stream = self._Writer__record_builder, self._Writer__stream  # type: ignore[attr-defined]
        self._Writer__flush()  # type: ignore[attr-defined]
        chunk_start_offset = stream.tell()
        chunk_record.write(records)
        chunk_index = ChunkIndex(message_start_time=chunk_record.message_start_time,
                                 message_end_time=chunk_record.message_end_time,
                                 chunk_start_offset=chunk_start_offset, chunk_length=records.count,
                                 message_index_offsets={}, message_index_length=0, compression=chunk_record.compression,
                                 compressed_size=len(compressed), uncompressed_size=chunk_record.uncompressed_size)
        self._Writer__flush()  # type: ignore[attr-defined]
        message_index_start_offset = stream.tell()
        if self._Writer__index_types & IndexType.MESSAGE:  # type: ignore[attr-defined]
            for channel_id, index in message_indices.items():
                chunk_index.message_index_offsets[channel_id] = message_index_start_offset + records.count
                entries = index.records  # MessageIndex.write, in two writes
                records.write(_INDEX_HEAD.pack(_MESSAGE_INDEX_OPCODE, 6 + 16 * len(entries), channel_id, 16 * len(entries)))
                records.write(struct.pack(f"<{2 * len(entries)}Q", *chain.from_iterable(entries)))
        chunk_index.message_index_length = records.count
        self._Writer__flush()  # type: ignore[attr-defined]
        self._Writer__chunk_indices.append(chunk_index)  # type: ignore[attr-defined]


def _widen_time_ranges(stats: Any, chunk: Any, log_time: int) -> None:
    """The file's and the chunk's message time ranges, as mcap's Writer keeps them, with a message at
    ``log_time`` added (before the message counts go up: a count of 0 means no range yet)."""
    if stats.message_count == 0 or log_time < stats.message_start_time:
        stats.message_start_time = log_time
    if log_time > stats.message_end_time:
        stats.message_end_time = log_time
    if chunk.num_messages == 0 or log_time < chunk.message_start_time:
        chunk.message_start_time = log_time
    if log_time > chunk.message_end_time:
        chunk.message_end_time = log_time
