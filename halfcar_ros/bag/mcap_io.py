"""Minimal MCAP (v0) writing and tolerant scanning, written for speed and crash safety.

The format is the MCAP specification (https://mcap.dev/spec); all integers are little endian,
strings ``uint32 length + UTF-8``, maps ``uint32 byte length + entries``.  :class:`McapWriter`
packs each Message record with one ``struct`` call into the open chunk instead of building an
object per message as ``mcap.writer.Writer`` does (several times faster: doc/performance.md), and
lets the caller decide when a chunk is closed, which bounds what a SIGKILL can lose.  Every chunk
is written complete (Chunk record and its MessageIndex records) with one ``write`` and flushed, so
a killed writer leaves a file whose every chunk but possibly the last is intact; :func:`scan`
reads such a file up to the first incomplete record.  Chunks are uncompressed unless
``compression`` is ``"zstd"`` or ``"lz4"``; chunk CRCs and the summary CRC are computed.
"""

from __future__ import annotations

import os
import struct
import zlib
from array import array
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import BinaryIO

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

#: opcode, record length, channel id, sequence, log time, publish time (then the data)
MESSAGE_HEADER = struct.Struct("<BQHIQQ")
MESSAGE_DATA_OFFSET = MESSAGE_HEADER.size  # 31: data offset from the start of a Message record
LIBRARY = "halfcar_ros.bag"

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD_PREFIX = struct.Struct("<BQ")


class McapFormatError(ValueError):
    """Bytes that are not (or no longer) valid MCAP."""


# --------------------------------------------------------------------------------------------
# encoding helpers


def _string(text: str) -> bytes:
    raw = text.encode("utf-8")
    return _U32.pack(len(raw)) + raw


def _str_map(mapping: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in mapping.items())
    return _U32.pack(len(body)) + body


def _record(opcode: int, content: bytes) -> bytes:
    return _RECORD_PREFIX.pack(opcode, len(content)) + content


def header_record(profile: str, library: str = LIBRARY) -> bytes:
    return _record(OP_HEADER, _string(profile) + _string(library))


def schema_record(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return _record(OP_SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding) + _U32.pack(len(data)) + data)


def channel_record(channel_id: int, schema_id: int, topic: str, encoding: str, metadata: Mapping[str, str]) -> bytes:
    return _record(
        OP_CHANNEL,
        _U16.pack(channel_id) + _U16.pack(schema_id) + _string(topic) + _string(encoding) + _str_map(metadata),
    )


def metadata_record(name: str, metadata: Mapping[str, str]) -> bytes:
    return _record(OP_METADATA, _string(name) + _str_map(metadata))


# --------------------------------------------------------------------------------------------
# writer


@dataclass
class _OpenChannel:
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
        self._channels: dict[int, _OpenChannel] = {}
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
        self._channels[channel_id] = _OpenChannel(channel_id)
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
    def channel(self, channel_id: int) -> _OpenChannel:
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
        if self.compression == "zstd":
            import zstandard

            payload = zstandard.ZstdCompressor(level=1).compress(records)
        elif self.compression == "lz4":
            import lz4.frame  # type: ignore[import-untyped]

            payload = lz4.frame.compress(records)
        else:
            payload = records
        times = [ch.index[0::2] for ch in self._channels.values() if ch.index]
        start = min(min(t) for t in times)
        end = max(max(t) for t in times)
        content = (
            struct.pack("<QQQI", start, end, len(records), crc) + _string(self.compression) + _U64.pack(len(payload))
        )
        chunk_head = _RECORD_PREFIX.pack(OP_CHUNK, len(content) + len(payload)) + content
        chunk_offset = self._pos
        chunk_length = len(chunk_head) + len(payload)
        index_parts: list[bytes] = []
        index_offsets: dict[int, int] = {}
        pos = chunk_offset + chunk_length
        n_messages = 0
        for cid, ch in self._channels.items():
            if not ch.index:
                continue
            entries = ch.index.tobytes()
            rec = _record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(entries)) + entries)
            index_offsets[cid] = pos
            pos += len(rec)
            index_parts.append(rec)
            n = len(ch.index) // 2
            ch.count += n
            self.channel_counts[cid] += n
            n_messages += n
            ch.index = array("Q")
        index_blob = b"".join(index_parts)
        self._file.write(chunk_head)
        self._file.write(payload)
        self._file.write(index_blob)
        self._pos = pos
        self._chunks.append(
            ChunkInfo(start, end, chunk_offset, chunk_length, index_offsets, len(index_blob),
                      self.compression, len(payload), len(records))
        )  # fmt: skip
        self.message_count += n_messages
        self.start_time = min(self.start_time, start)
        self.end_time = max(self.end_time, end)
        self._chunk.clear()  # the same object: writers may hold a reference to it
        self.flush()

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
        self._put(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self._pos
        groups: list[tuple[int, bytes]] = []
        if self._schemas:
            groups.append((OP_SCHEMA, b"".join(self._schemas)))
        if self._channel_records:
            groups.append((OP_CHANNEL, b"".join(self._channel_records)))
        counts = b"".join(_U16.pack(cid) + _U64.pack(n) for cid, n in self.channel_counts.items())
        start = self.start_time if self.message_count else 0
        stats = (
            struct.pack(
                "<QHIIIIQQ",
                self.message_count,
                len(self._schemas),
                len(self._channel_records),
                0,
                len(self._metadata_index),
                len(self._chunks),
                start,
                self.end_time,
            )
            + _U32.pack(len(counts))
            + counts
        )
        groups.append((OP_STATISTICS, _record(OP_STATISTICS, stats)))
        if self._chunks:
            groups.append((OP_CHUNK_INDEX, b"".join(_chunk_index_record(c) for c in self._chunks)))
        if self._metadata_index:
            groups.append(
                (
                    OP_METADATA_INDEX,
                    b"".join(
                        _record(OP_METADATA_INDEX, _U64.pack(off) + _U64.pack(length) + _string(name))
                        for off, length, name in self._metadata_index
                    ),
                )
            )
        summary = bytearray()
        offsets = bytearray()
        for opcode, blob in groups:
            offsets += _record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, summary_start + len(summary), len(blob)))
            summary += blob
        summary_offset_start = summary_start + len(summary)
        tail = bytes(summary) + bytes(offsets)
        footer_head = _RECORD_PREFIX.pack(OP_FOOTER, 20) + struct.pack("<QQ", summary_start, summary_offset_start)
        crc = zlib.crc32(tail + footer_head)
        self._put(tail + footer_head + _U32.pack(crc) + MAGIC)
        self.flush()
        self._file.close()
        self.finished = True

    def abandon(self) -> None:
        """Close the file without a summary (tests of crash recovery; errors while writing)."""
        if not self.finished:
            self._file.close()
            self.finished = True


def _chunk_index_record(c: ChunkInfo) -> bytes:
    offsets = b"".join(_U16.pack(cid) + _U64.pack(off) for cid, off in c.index_offsets.items())
    return _record(
        OP_CHUNK_INDEX,
        struct.pack("<QQQQ", c.start_time, c.end_time, c.offset, c.length)
        + _U32.pack(len(offsets))
        + offsets
        + _U64.pack(c.index_length)
        + _string(c.compression)
        + struct.pack("<QQ", c.compressed_size, c.uncompressed_size),
    )


# --------------------------------------------------------------------------------------------
# scanning (reading without the summary; tolerant of a truncated end)


class _Cursor:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: memoryview, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def u16(self) -> int:
        (v,) = _U16.unpack_from(self.buf, self.pos)
        self.pos += 2
        return int(v)

    def u32(self) -> int:
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(v)

    def u64(self) -> int:
        (v,) = _U64.unpack_from(self.buf, self.pos)
        self.pos += 8
        return int(v)

    def string(self) -> str:
        n = self.u32()
        text = bytes(self.buf[self.pos : self.pos + n]).decode("utf-8")
        self.pos += n
        return text

    def blob(self, n: int) -> memoryview:
        out = self.buf[self.pos : self.pos + n]
        self.pos += n
        return out

    def str_map(self) -> dict[str, str]:
        end = self.pos + self.u32()
        out: dict[str, str] = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        return out


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class Chunk:
    """A Chunk record: where its (possibly compressed) records are in the buffer."""

    start_time: int
    end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    records: memoryview  # compressed payload as stored
    complete: bool  # False for a chunk cut off by the end of the file

    def decompressed(self) -> bytes | memoryview:
        if self.compression == "":
            return self.records
        if not self.complete:
            raise McapFormatError("truncated compressed chunk")
        if self.compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompress(bytes(self.records), max_output_size=self.uncompressed_size)
        if self.compression == "lz4":
            import lz4.frame  # type: ignore[import-untyped]

            return bytes(lz4.frame.decompress(bytes(self.records)))
        raise McapFormatError(f"unsupported chunk compression {self.compression!r}")


def parse_schema(content: memoryview) -> Schema:
    c = _Cursor(content)
    sid = c.u16()
    name = c.string()
    encoding = c.string()
    n = c.u32()
    return Schema(sid, name, encoding, bytes(c.blob(n)))


def parse_channel(content: memoryview) -> Channel:
    c = _Cursor(content)
    cid = c.u16()
    sid = c.u16()
    topic = c.string()
    encoding = c.string()
    return Channel(cid, sid, topic, encoding, c.str_map())


def parse_metadata(content: memoryview) -> tuple[str, dict[str, str]]:
    c = _Cursor(content)
    name = c.string()
    return name, c.str_map()


def parse_chunk(content: memoryview, complete: bool = True) -> Chunk:
    c = _Cursor(content)
    start, end, usize = c.u64(), c.u64(), c.u64()
    crc = c.u32()
    compression = c.string()
    n = c.u64()
    records = content[c.pos : c.pos + n]
    if complete and len(records) != n:
        raise McapFormatError("chunk records shorter than declared")
    return Chunk(start, end, usize, crc, compression, records, complete and len(records) == n)


def parse_message_index(content: memoryview) -> tuple[int, memoryview]:
    """(channel id, the raw (log_time u64, offset u64) pairs)."""
    c = _Cursor(content)
    cid = c.u16()
    n = c.u32()
    return cid, c.blob(n)


@dataclass
class ScanResult:
    """Top-level records of a file, read from the start, up to the first incomplete record."""

    header_profile: str = ""
    header_library: str = ""
    records: list[tuple[int, int, int]] = field(default_factory=list)  # (opcode, content start, content end)
    valid_end: int = 0  # end of the last complete record
    truncated_chunk: tuple[int, int] | None = None  # (content start, file end) of a chunk cut off
    has_data_end: bool = False
    has_footer: bool = False
    size: int = 0

    @property
    def incomplete_bytes(self) -> int:
        return self.size - self.valid_end


def scan(buf: memoryview) -> ScanResult:
    """Walk the top-level records of an MCAP buffer from its start.

    Stops at the footer, at the first record that extends past the end of the buffer, or at an
    unknown opcode (garbage after a crash).  Raises :class:`McapFormatError` if the buffer does not
    start with the MCAP magic and a Header record.
    """
    size = len(buf)
    result = ScanResult(size=size)
    if size < len(MAGIC) or bytes(buf[: len(MAGIC)]) != MAGIC:
        raise McapFormatError("not an MCAP file (no MCAP magic at the start)")
    pos = len(MAGIC)
    if pos + 9 > size or buf[pos] != OP_HEADER:
        raise McapFormatError("MCAP file without a complete Header record")
    result.valid_end = pos
    while pos + 9 <= size:
        opcode, length = _RECORD_PREFIX.unpack_from(buf, pos)
        start = pos + 9
        end = start + length
        if opcode == 0 or opcode > OP_DATA_END:
            break
        if end > size:
            if opcode == OP_CHUNK:
                result.truncated_chunk = (start, size)
            break
        if opcode == OP_HEADER:
            c = _Cursor(buf[start:end])
            result.header_profile = c.string()
            result.header_library = c.string()
        result.records.append((opcode, start, end))
        result.valid_end = end
        pos = end
        if opcode == OP_DATA_END:
            result.has_data_end = True
        if opcode == OP_FOOTER:
            result.has_footer = end + len(MAGIC) <= size and bytes(buf[end : end + len(MAGIC)]) == MAGIC
            if result.has_footer:
                result.valid_end = end + len(MAGIC)
            break
    return result


def iter_chunk_records(records: bytes | memoryview) -> Iterator[tuple[int, int, int]]:
    """(opcode, content start, content end) of each complete record inside chunk records."""
    view = memoryview(records)
    size = len(view)
    pos = 0
    while pos + 9 <= size:
        opcode, length = _RECORD_PREFIX.unpack_from(view, pos)
        end = pos + 9 + length
        if end > size or opcode == 0 or opcode > OP_DATA_END:
            return
        yield opcode, pos + 9, end
        pos = end


def parse_message(content: memoryview) -> tuple[int, int, int, int, memoryview]:
    """(channel id, sequence, log time, publish time, data) of a Message record's content."""
    cid, seq, log_time, pub_time = struct.unpack_from("<HIQQ", content, 0)
    return int(cid), int(seq), int(log_time), int(pub_time), content[22:]
