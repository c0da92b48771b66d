"""The MCAP (v0) record format: opcodes, and encoding and parsing each record kind used here.

The format is the MCAP specification (https://mcap.dev/spec): all integers little endian, strings
``uint32 length + UTF-8``, maps ``uint32 byte length + entries``, each record ``opcode u8, length
u64, content``.  The writer (:mod:`~halfcar_ros.bag.mcap_writer`), the scanner
(:mod:`~halfcar_ros.bag.mcap_scan`) and the readers share these definitions.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass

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

U16 = struct.Struct("<H")
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")
RECORD_PREFIX = struct.Struct("<BQ")


class McapFormatError(ValueError):
    """Bytes that are not (or no longer) valid MCAP."""


# --------------------------------------------------------------------------------------------
# encoding


def encode_string(text: str) -> bytes:
    raw = text.encode("utf-8")
    return U32.pack(len(raw)) + raw


def encode_str_map(mapping: Mapping[str, str]) -> bytes:
    body = b"".join(encode_string(k) + encode_string(v) for k, v in mapping.items())
    return U32.pack(len(body)) + body


def encode_record(opcode: int, content: bytes) -> bytes:
    return RECORD_PREFIX.pack(opcode, len(content)) + content


def header_record(profile: str, library: str = LIBRARY) -> bytes:
    return encode_record(OP_HEADER, encode_string(profile) + encode_string(library))


def schema_record(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return encode_record(
        OP_SCHEMA, U16.pack(schema_id) + encode_string(name) + encode_string(encoding) + U32.pack(len(data)) + data
    )


def channel_record(channel_id: int, schema_id: int, topic: str, encoding: str, metadata: Mapping[str, str]) -> bytes:
    return encode_record(
        OP_CHANNEL,
        U16.pack(channel_id)
        + U16.pack(schema_id)
        + encode_string(topic)
        + encode_string(encoding)
        + encode_str_map(metadata),
    )


def metadata_record(name: str, metadata: Mapping[str, str]) -> bytes:
    return encode_record(OP_METADATA, encode_string(name) + encode_str_map(metadata))


# --------------------------------------------------------------------------------------------
# parsing


class _Cursor:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: memoryview, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def u16(self) -> int:
        (v,) = U16.unpack_from(self.buf, self.pos)
        self.pos += 2
        return int(v)

    def u32(self) -> int:
        (v,) = U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(v)

    def u64(self) -> int:
        (v,) = U64.unpack_from(self.buf, self.pos)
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


def parse_header(content: memoryview) -> tuple[str, str]:
    """(profile, library) of a Header record's content."""
    c = _Cursor(content)
    profile = c.string()
    return profile, c.string()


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


def parse_message(content: memoryview) -> tuple[int, int, int, int, memoryview]:
    """(channel id, sequence, log time, publish time, data) of a Message record's content."""
    cid, seq, log_time, pub_time = struct.unpack_from("<HIQQ", content, 0)
    return int(cid), int(seq), int(log_time), int(pub_time), content[22:]
