"""A lean MCAP writer for the flight log: the records of the ``mcap`` package's Writer, cheaper per message.

The flight recorder adds about a dozen messages per tick, and a lockstep simulation runs
thousands of ticks a second. The ``mcap`` package's :class:`mcap.writer.Writer` builds a
``Message`` record object per message and writes its five fields one by one into a ``BytesIO``;
here a message is one ``struct.pack`` into a list and two appends to the chunk's indexes, and the
chunk's message indexes are packed in one call each (docs/benchmarks.md has the measured cost).

The file has what that Writer writes with its defaults (chunks with per-channel message indexes,
a summary with the schemas, channels, statistics, chunk and metadata indexes and summary offsets, a
footer with the summary's CRC), so the ``mcap`` package's readers and Foxglove read it the same
way. Two differences: schemas and channels are written in the data section before the first
chunk (not inside it), so they are on disk before the first message; and zstd compresses at level
1 (the fastest level whose ratio on these logs is as good as the default's; readers do not care).
Every record but the message and its index goes through :mod:`mcap.records`.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from typing import Protocol

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC

#: chunk compression name (as the MCAP chunk record spells it) per recorder setting
COMPRESSIONS = ("zstd", "lz4", "none")
CHUNK_SIZE = 1024 * 1024  # [bytes] uncompressed; a chunk is closed beyond this (mcap's Writer default)
ZSTD_LEVEL = 1

_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_FIXED = _MESSAGE.size - 9  # the message record's length without its data


class Stream(Protocol):
    """What the writer needs of its output (a file, or :class:`~rov_hil.runtime.valid_mcap.ValidTailFile`)."""

    def write(self, data: bytes) -> int: ...

    def tell(self) -> int: ...

    def flush(self) -> None: ...


def _compressor(compression: str):
    """The chunk compression function and the name the chunk record carries."""
    if compression == "zstd":
        import zstandard  # noqa: PLC0415 - the mcap package's own dependency for zstd

        return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress, "zstd"
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]  # noqa: PLC0415 - as the mcap package imports it

        return lz4.frame.compress, "lz4"
    if compression == "none":
        return None, ""
    raise ValueError(f"compression {compression!r} must be one of {', '.join(COMPRESSIONS)}")


def message_index(channel_id: int, entries: list[int]) -> bytes:
    """A MessageIndex record of one channel; ``entries`` is (log time, offset) pairs, flattened."""
    n = len(entries)
    return struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 6 + 8 * n, channel_id, 8 * n, *entries)


class McapWriter:
    """Write an MCAP file: header, metadata, schemas, channels, then chunks of messages, then the summary.

    The methods have the names and arguments of :class:`mcap.writer.Writer`'s. Not thread safe:
    one thread writes.

    Parameters
    ----------
    stream : Stream
        The output; the writer calls ``write``, ``tell`` and (in :meth:`flush`) ``flush``.
    compression : str
        ``zstd``, ``lz4`` or ``none``, per chunk.
    chunk_size : int
        [bytes] a chunk is closed once its uncompressed messages exceed this.
    """

    def __init__(self, stream: Stream, *, compression: str = "zstd", chunk_size: int = CHUNK_SIZE):
        self._stream = stream
        self._compress, self._compression = _compressor(compression)
        self._chunk_size = int(chunk_size)
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: defaultdict[int, int] = defaultdict(int)
        self._messages = 0
        self._start_time = self._end_time = 0  # [ns] of all messages
        self._reset_chunk()

    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0  # [bytes] of the chunk's records so far
        self._index: dict[int, list[int]] = {}  # channel id → flattened (log time, offset) pairs
        self._chunk_start = self._chunk_end = 0

    def _write_record(self, record) -> None:
        b = RecordBuilder()
        record.write(b)
        self._stream.write(b.end())

    # --- the data section -----------------------------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        """The magic and the header."""
        self._stream.write(MCAP0_MAGIC)
        self._write_record(Header(profile=profile, library=library))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (indexed in the summary)."""
        self._finish_chunk()
        offset = self._stream.tell()
        b = RecordBuilder()
        Metadata(name=name, metadata=data).write(b)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=b.count, name=name))
        self._stream.write(b.end())

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Write a schema record; returns its id (1, 2, ...)."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._finish_chunk()
        self._write_record(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """Write a channel record; returns its id (1, 2, ...)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._finish_chunk()
        self._write_record(channel)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """Add a message to the current chunk (closed and written once it exceeds the chunk size)."""
        if self._size == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = []
        entries += (log_time, self._size)
        self._parts.append(_MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence,
                                         log_time, publish_time))
        self._parts.append(data)
        self._size += _MESSAGE.size + len(data)
        self._counts[channel_id] += 1
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Write the current chunk and its message indexes (nothing without messages)."""
        if self._size == 0:
            return
        data = b"".join(self._parts)
        packed = data if self._compress is None else self._compress(data)
        if self._messages == 0:
            self._start_time, self._end_time = self._chunk_start, self._chunk_end
        else:
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
        self._messages += sum(len(e) for e in self._index.values()) // 2
        chunk = Chunk(compression=self._compression, data=packed, message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(data),
                      uncompressed_size=len(data))
        start = self._stream.tell()
        b = RecordBuilder()
        chunk.write(b)
        length = b.count
        self._stream.write(b.end())
        index_start = start + length
        offsets, at, records = {}, index_start, []
        for channel_id, entries in self._index.items():
            record = message_index(channel_id, entries)
            offsets[channel_id] = at
            at += len(record)
            records.append(record)
        self._stream.write(b"".join(records))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
            chunk_start_offset=start, chunk_length=length, message_index_offsets=offsets,
            message_index_length=at - index_start, compression=chunk.compression,
            compressed_size=len(packed), uncompressed_size=chunk.uncompressed_size))
        self._reset_chunk()

    def flush(self) -> None:
        """Close the chunk in progress (if it has messages) and flush the stream."""
        self._finish_chunk()
        self._stream.flush()

    # --- the summary ------------------------------------------------------------------------------
    def finish(self) -> None:
        """The last chunk, the data end, the summary, the footer and the closing magic (the stream
        stays open)."""
        self._finish_chunk()
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._stream.tell()
        b = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records) -> None:
            begin = b.count
            for r in records:
                r.write(b)
            if b.count > begin:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                             group_length=b.count - begin))

        stats = Statistics(attachment_count=0, channel_count=len(self._channels),
                           channel_message_counts=dict(self._counts), chunk_count=len(self._chunk_indexes),
                           message_count=self._messages, message_start_time=self._start_time,
                           message_end_time=self._end_time, metadata_count=len(self._metadata_indexes),
                           schema_count=len(self._schemas))
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + b.count
        for o in offsets:
            o.write(b)
        summary = b.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        self._stream.write(summary)
        self._write_record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                  summary_crc=crc))
        self._stream.write(MCAP0_MAGIC)
