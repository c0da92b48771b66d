"""Writing one MCAP file fast and crash safe: schemas and channels at once, messages in chunks.

:class:`McapWriter` packs each Message record with one ``struct`` call into the open chunk instead
of building an object per message as ``mcap.writer.Writer`` does (several times faster:
doc/performance.md), and lets the caller decide when a chunk is closed, which bounds what a
SIGKILL can lose.  Every chunk is written complete (Chunk record and its MessageIndex records)
with one ``write`` and flushed, so a killed writer leaves a file whose every chunk but possibly
the last is intact (:func:`~halfcar_ros.bag.mcap_scan.scan` reads it).  Chunks are uncompressed
unless ``compression`` is ``"zstd"`` or ``"lz4"``; chunk CRCs and the summary CRC are computed.
"""

from __future__ import annotations

import os
import struct
import zlib
from array import array
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import BinaryIO

from halfcar_ros.bag.mcap_records import (
    LIBRARY,
    MAGIC,
    MESSAGE_HEADER,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    OP_SUMMARY_OFFSET,
    RECORD_PREFIX,
    U16,
    U32,
    U64,
    channel_record,
    encode_record,
    encode_string,
    header_record,
    metadata_record,
    schema_record,
)


@dataclass
class OpenChannel:
    channel_id: int
    sequence: int = 0
    count: int = 0
    index: array[int] = field(default_factory=lambda: array("Q"))  # flat (log_time, offset) pairs


@dataclass(frozen=True)
class ChunkInfo:
    start_time: int
    end_time: int
    offset: int
    length: int
    index_offsets: dict[int, int]
    index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


class McapWriter:
    """Writes one MCAP file: schemas and channels as they are added, messages in chunks.

    ``add_message`` appends to the open chunk; :meth:`close_chunk` writes it (and its message
    indexes) to the file and flushes the file object (``fsync=True`` also forces it to disk);
    :meth:`finish` writes the summary and footer.  The file is created exclusively (never
    overwritten).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        profile: str = "ros2",
        chunk_size: int = 1 << 20,
        compression: str = "",
        fsync: bool = False,
        library: str = LIBRARY,
    ) -> None:
        if compression not in ("", "none", "zstd", "lz4"):
            raise ValueError(f"unknown MCAP chunk compression {compression!r}; allowed: none, zstd, lz4")
        self.compression = "" if compression == "none" else compression
        self.chunk_size = chunk_size
        self.fsync = fsync
        self._file: BinaryIO = open(path, "xb")
        self._pos = 0
        self._schemas: list[bytes] = []
        self._channel_records: list[bytes] = []
        self._channels: dict[int, OpenChannel] = {}
        self._chunks: list[ChunkInfo] = []
        self._metadata_index: list[tuple[int, int, str]] = []
        self._chunk = bytearray()
        self.message_count = 0
        self.start_time = 2**64 - 1
        self.end_time = 0
        self.channel_counts: dict[int, int] = {}
        self.finished = False
        self._put(MAGIC + header_record(profile, library))
        self._file.flush()

    # -- records outside chunks
    def _put(self, blob: bytes) -> None:
        self._file.write(blob)
        self._pos += len(blob)

    def add_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        rec = schema_record(schema_id, name, encoding, data)
        self._schemas.append(rec)
        self._put(rec)

    def add_channel(
        self, channel_id: int, schema_id: int, topic: str, encoding: str, metadata: Mapping[str, str]
    ) -> None:
        if channel_id in self._channels:
            raise ValueError(f"channel id {channel_id} already in use")
        rec = channel_record(channel_id, schema_id, topic, encoding, metadata)
        self._channel_records.append(rec)
        self._channels[channel_id] = OpenChannel(channel_id)
        self.channel_counts[channel_id] = 0
        self._put(rec)

    def add_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        """A Metadata record (written at once, between chunks; the open chunk is closed first)."""
        self.close_chunk()
        rec = metadata_record(name, metadata)
        self._metadata_index.append((self._pos, len(rec), name))
        self._put(rec)
        self.flush()

    # -- messages
    def channel(self, channel_id: int) -> OpenChannel:
        """The open channel (sequence counter and message index of the open chunk)."""
        return self._channels[channel_id]

    @property
    def chunk_buffer(self) -> bytearray:
        """The open chunk's records (the same object for the writer's whole life)."""
        return self._chunk

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None, sequence: int | None = None
    ) -> None:
        ch = self._channels[channel_id]
        buf = self._chunk
        offset = len(buf)
        if sequence is None:
            sequence = ch.sequence
            ch.sequence = (sequence + 1) & 0xFFFFFFFF
        pub = log_time if publish_time is None else publish_time
        buf += MESSAGE_HEADER.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, pub)
        buf += data
        ch.index.append(log_time)
        ch.index.append(offset)
        if len(buf) >= self.chunk_size:
            self.close_chunk()

    @property
    def pending_bytes(self) -> int:
        """Bytes of messages in the open chunk (not yet in the file)."""
        return len(self._chunk)

    def close_chunk(self) -> None:
        """Write the open chunk and its message indexes to the file (one write) and flush."""
        if not self._chunk:
            return
        records = bytes(self._chunk)
        crc = zlib.crc32(records)
        payload = _compress(records, self.compression)
        times = [ch.index[0::2] for ch in self._channels.values() if ch.index]
        start = min(min(t) for t in times)
        end = max(max(t) for t in times)
        content = (
            struct.pack("<QQQI", start, end, len(records), crc) + encode_string(self.compression)
            + U64.pack(len(payload))
        )  # fmt: skip
        chunk_head = RECORD_PREFIX.pack(OP_CHUNK, len(content) + len(payload)) + content
        chunk_offset = self._pos
        chunk_length = len(chunk_head) + len(payload)
        index_blob, index_offsets, n_messages = self._take_indexes(chunk_offset + chunk_length)
        self._file.write(chunk_head)
        self._file.write(payload)
        self._file.write(index_blob)
        self._pos = chunk_offset + chunk_length + len(index_blob)
        self._chunks.append(
            ChunkInfo(start, end, chunk_offset, chunk_length, index_offsets, len(index_blob),
                      self.compression, len(payload), len(records))
        )  # fmt: skip
        self.message_count += n_messages
        self.start_time = min(self.start_time, start)
        self.end_time = max(self.end_time, end)
        self._chunk.clear()  # the same object: writers may hold a reference to it
        self.flush()

    def _take_indexes(self, pos: int) -> tuple[bytes, dict[int, int], int]:
        """The open chunk's MessageIndex records (written from file offset ``pos``), their offsets per
        channel and the number of messages; the channels' indexes restart empty."""
        index_parts: list[bytes] = []
        index_offsets: dict[int, int] = {}
        n_messages = 0
        for cid, ch in self._channels.items():
            if not ch.index:
                continue
            entries = ch.index.tobytes()
            rec = encode_record(OP_MESSAGE_INDEX, U16.pack(cid) + U32.pack(len(entries)) + entries)
            index_offsets[cid] = pos
            pos += len(rec)
            index_parts.append(rec)
            n = len(ch.index) // 2
            ch.count += n
            self.channel_counts[cid] += n
            n_messages += n
            ch.index = array("Q")
        return b"".join(index_parts), index_offsets, n_messages

    def flush(self) -> None:
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())

    # -- end
    def finish(self) -> None:
        """Close the open chunk, write DataEnd, the summary and the footer, and close the file."""
        if self.finished:
            return
        self.close_chunk()
        self._put(encode_record(OP_DATA_END, U32.pack(0)))
        summary_start = self._pos
        summary = bytearray()
        offsets = bytearray()
        for opcode, blob in self._summary_groups():
            offsets += encode_record(
                OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, summary_start + len(summary), len(blob))
            )
            summary += blob
        summary_offset_start = summary_start + len(summary)
        tail = bytes(summary) + bytes(offsets)
        footer_head = RECORD_PREFIX.pack(OP_FOOTER, 20) + struct.pack("<QQ", summary_start, summary_offset_start)
        crc = zlib.crc32(tail + footer_head)
        self._put(tail + footer_head + U32.pack(crc) + MAGIC)
        self.flush()
        self._file.close()
        self.finished = True

    def _summary_groups(self) -> list[tuple[int, bytes]]:
        """The summary section's record groups, (opcode, records), in file order."""
        groups: list[tuple[int, bytes]] = []
        if self._schemas:
            groups.append((OP_SCHEMA, b"".join(self._schemas)))
        if self._channel_records:
            groups.append((OP_CHANNEL, b"".join(self._channel_records)))
        groups.append((OP_STATISTICS, encode_record(OP_STATISTICS, self._statistics())))
        if self._chunks:
            groups.append((OP_CHUNK_INDEX, b"".join(_chunk_index_record(c) for c in self._chunks)))
        if self._metadata_index:
            index = b"".join(
                encode_record(OP_METADATA_INDEX, U64.pack(off) + U64.pack(length) + encode_string(name))
                for off, length, name in self._metadata_index
            )
            groups.append((OP_METADATA_INDEX, index))
        return groups

    def _statistics(self) -> bytes:
        """The content of the Statistics record: counts, time span and messages per channel."""
        counts = b"".join(U16.pack(cid) + U64.pack(n) for cid, n in self.channel_counts.items())
        start = self.start_time if self.message_count else 0
        return (
            struct.pack(
                "<QHIIIIQQ", self.message_count, len(self._schemas), len(self._channel_records), 0,
                len(self._metadata_index), len(self._chunks), start, self.end_time,
            )
            + U32.pack(len(counts))
            + counts
        )  # fmt: skip

    def abandon(self) -> None:
        """Close the file without a summary (tests of crash recovery; errors while writing)."""
        if not self.finished:
            self._file.close()
            self.finished = True


def _compress(records: bytes, compression: str) -> bytes:
    """A chunk's records as stored: compressed with ``zstd`` or ``lz4``, or as they are."""
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=1).compress(records)
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        return bytes(lz4.frame.compress(records))
    return records


def _chunk_index_record(c: ChunkInfo) -> bytes:
    offsets = b"".join(U16.pack(cid) + U64.pack(off) for cid, off in c.index_offsets.items())
    return encode_record(
        OP_CHUNK_INDEX,
        struct.pack("<QQQQ", c.start_time, c.end_time, c.offset, c.length)
        + U32.pack(len(offsets))
        + offsets
        + U64.pack(c.index_length)
        + encode_string(c.compression)
        + struct.pack("<QQ", c.compressed_size, c.uncompressed_size),
    )
