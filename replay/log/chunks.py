"""An MCAP writer with a fast message path: the bytes of ``mcap.writer.Writer`` (zstd
chunks, CRCs of the chunks, the data section and the summary, every index, repeated
schemas and channels, statistics and summary offsets), with less work per message.

``mcap``'s writer builds a ``Message`` dataclass for every message and writes its fields
one ``struct.pack`` at a time into a ``BytesIO``, and a replay's trace writes eleven
messages a step. Here a message is one ``struct.pack`` appended to
the open chunk's ``bytearray``, and its index entry two integers. Every other record
(header, schema, channel, metadata, attachment, chunk, the indexes, statistics, summary
offsets, footer) is ``mcap``'s own record class, written by its own ``write``, so the file
is the one ``mcap.writer.Writer`` writes for the same calls, byte for byte (a test
compares them).
"""

from __future__ import annotations

import struct
import zlib
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, times
_MESSAGE_FIELDS = 2 + 4 + 8 + 8  # [bytes] before the message data


def _end(builder: RecordBuilder) -> bytes:
    """The bytes a ``RecordBuilder`` holds (it is emptied)."""
    return bytes(builder.end())  # type: ignore[no-untyped-call]


class ChunkWriter:
    """Writes an MCAP file to ``stream`` (a binary file with ``tell``), chunks of at most
    about ``chunk_size`` [bytes] before compression. The verbs are ``mcap``'s:
    :meth:`start`, :meth:`register_schema`, :meth:`register_channel`,
    :meth:`add_metadata`, :meth:`add_attachment`, :meth:`add_message`, :meth:`finish`.
    Timestamps are integer nanoseconds."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._crc = 0  # of the data section so far
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}  # messages per channel, in order of first message
        self._messages = self._attachments = self._metadata = self._chunk_count = 0
        self._start_time = self._end_time = 0
        # the open chunk: its bytes, its messages' times and the index entries by channel
        self._chunk = bytearray()
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._index: dict[int, list[tuple[int, int]]] = {}

    # -- records ---------------------------------------------------------------------

    def _emit(self, data: bytes | bytearray) -> None:
        """Write ``data`` to the data section (and its running CRC)."""
        self._crc = zlib.crc32(data, self._crc)
        self._stream.write(data)

    @staticmethod
    def _bytes(*records: McapRecord) -> bytes:
        b = RecordBuilder()
        for rec in records:
            rec.write(b)
        return _end(b)

    def start(self, profile: str = "", library: str = "") -> None:
        """The magic and the header record."""
        self._emit(MAGIC)
        self._emit(self._bytes(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema (written into the open chunk, as ``mcap`` does); its id (from 1)."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._chunk += self._bytes(schema)
        self._maybe_finish_chunk()
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """A channel (into the open chunk); its id (from 1)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, schema_id=schema_id,
                          message_encoding=message_encoding, metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._chunk += self._bytes(channel)
        self._maybe_finish_chunk()
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (outside the chunks) and its index."""
        offset = self._stream.tell()
        raw = self._bytes(Metadata(name=name, metadata=data))
        self._metadata += 1
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(raw), name=name))
        self._emit(raw)

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str,
                       data: bytes) -> None:
        """An attachment record (outside the chunks) and its index."""
        offset = self._stream.tell()
        raw = self._bytes(Attachment(create_time=create_time, log_time=log_time, name=name,
                                     media_type=media_type, data=data))
        self._attachments += 1
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=len(raw), create_time=create_time, log_time=log_time,
            data_size=len(data), name=name, media_type=media_type))
        self._emit(raw)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """A message in the open chunk (which is written out once it is full)."""
        if self._messages == 0 or log_time < self._start_time:
            self._start_time = log_time
        if log_time > self._end_time:
            self._end_time = log_time
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._messages += 1
        if self._chunk_messages == 0 or log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        chunk = self._chunk
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = []
        entries.append((log_time, len(chunk)))
        self._chunk_messages += 1
        chunk += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id,
                               sequence, log_time, publish_time)
        chunk += data
        if len(chunk) > self._chunk_size:
            self._finish_chunk()

    def _maybe_finish_chunk(self) -> None:
        if len(self._chunk) > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Compress the open chunk and write it with its message indexes (a chunk without
        messages stays open, as in ``mcap``)."""
        if self._chunk_messages == 0:
            return
        self._chunk_count += 1
        raw = bytes(self._chunk)
        packed = zstandard.compress(raw)
        chunk = Chunk(compression="zstd", data=packed, message_start_time=self._chunk_start,
                      message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(raw),
                      uncompressed_size=len(raw))
        start = self._stream.tell()
        chunk_bytes = self._bytes(chunk)
        self._emit(chunk_bytes)
        index_start = start + len(chunk_bytes)
        b = RecordBuilder()
        offsets = {}
        for channel_id, entries in self._index.items():
            offsets[channel_id] = index_start + b.count
            MessageIndex(channel_id=channel_id, records=entries).write(b)
        indexes = _end(b)
        self._emit(indexes)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=start, chunk_length=len(chunk_bytes),
            message_index_offsets=offsets, message_index_length=len(indexes),
            compression="zstd", compressed_size=len(packed), uncompressed_size=len(raw)))
        self._chunk = bytearray()
        self._chunk_messages = self._chunk_start = self._chunk_end = 0
        self._index = {}

    def finish(self) -> None:
        """The last chunk, the data end, the summary section, the footer and the magic (the
        stream is left open)."""
        self._finish_chunk()
        self._emit(self._bytes(DataEnd(self._crc)))
        summary_start = self._stream.tell()
        b = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[McapRecord]) -> None:
            at = b.count
            for rec in records:
                rec.write(b)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + at,
                                        group_length=b.count - at))

        stats = Statistics(
            attachment_count=self._attachments, channel_count=len(self._channels),
            channel_message_counts=dict(self._counts), chunk_count=self._chunk_count,
            message_count=self._messages, metadata_count=self._metadata,
            message_start_time=self._start_time, message_end_time=self._end_time,
            schema_count=len(self._schemas))
        group(Opcode.SCHEMA, list(self._schemas))
        group(Opcode.CHANNEL, list(self._channels))
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, list(self._chunk_indexes))
        group(Opcode.ATTACHMENT_INDEX, list(self._attachment_indexes))
        group(Opcode.METADATA_INDEX, list(self._metadata_indexes))
        offsets_start = summary_start + b.count
        for g in groups:
            g.write(b)
        summary = _end(b)
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     offsets_start), crc)
        self._stream.write(summary)
        self._stream.write(self._bytes(Footer(summary_start=summary_start,
                                              summary_offset_start=offsets_start,
                                              summary_crc=crc)))
        self._stream.write(MAGIC)
