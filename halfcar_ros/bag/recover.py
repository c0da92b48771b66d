"""Every complete record an MCAP file still holds, whatever cut it short (SIGKILL, power loss).

A killed :class:`~halfcar_ros.bag.writer.BagWriter` leaves a file without DataEnd, summary and
footer whose chunks are complete except possibly the last one.  :func:`recover` keeps the
schemas, channels, metadata and messages of every complete chunk whose CRC matches, and the
complete messages at the start of an uncompressed chunk cut off at the end; it notes in the
file's :class:`~halfcar_ros.bag.repair_report.FileRepair` what it found and dropped.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

from halfcar_ros.bag.mcap_records import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    Channel,
    Chunk,
    McapFormatError,
    Schema,
    parse_channel,
    parse_chunk,
    parse_message,
    parse_metadata,
    parse_schema,
)
from halfcar_ros.bag.mcap_scan import iter_chunk_records, scan
from halfcar_ros.bag.repair_report import FileRepair

#: A recovered message: (channel id, sequence, log time, publish time, data).
Message = tuple[int, int, int, int, bytes]


@dataclass
class Recovered:
    """The definitions and messages recovered from one file, in file order."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)

    def take_records(self, records: memoryview) -> tuple[int, int]:
        """The messages and definitions of chunk records: messages taken, and the end of the last complete record."""
        n = 0
        last = 0
        for opcode, start, end in iter_chunk_records(records):
            last = end
            content = records[start:end]
            if opcode == OP_MESSAGE:
                cid, seq, log_time, pub_time, data = parse_message(content)
                self.messages.append((cid, seq, log_time, pub_time, bytes(data)))
                n += 1
            elif opcode == OP_SCHEMA:
                s = parse_schema(content)
                self.schemas.setdefault(s.id, s)
            elif opcode == OP_CHANNEL:
                c = parse_channel(content)
                self.channels.setdefault(c.id, c)
        return n, last


def recover(buf: memoryview, rep: FileRepair) -> Recovered:
    """Every complete record of the MCAP file in ``buf``; ``rep`` gets what was found and dropped."""
    out = Recovered()
    if len(buf) < len(MAGIC) + 9:  # cut inside the magic or header: nothing to recover
        rep.incomplete_bytes = len(buf)
        return out
    try:
        result = scan(buf)
    except McapFormatError:  # header record incomplete
        rep.incomplete_bytes = len(buf)
        return out
    rep.complete = result.has_footer
    rep.incomplete_bytes = result.incomplete_bytes
    for opcode, start, end in result.records:
        content = buf[start:end]
        if opcode == OP_SCHEMA:
            s = parse_schema(content)
            out.schemas.setdefault(s.id, s)
        elif opcode == OP_CHANNEL:
            c = parse_channel(content)
            out.channels.setdefault(c.id, c)
        elif opcode == OP_METADATA:
            out.metadata.append(parse_metadata(content))
        elif opcode == OP_MESSAGE:
            cid, seq, log_time, pub_time, data = parse_message(content)
            out.messages.append((cid, seq, log_time, pub_time, bytes(data)))
        elif opcode == OP_CHUNK:
            _take_chunk(content, out, rep)
    if result.truncated_chunk is not None:
        _take_partial_chunk(buf, result.truncated_chunk, out, rep)
    return out


def _take_chunk(content: memoryview, out: Recovered, rep: FileRepair) -> None:
    """A complete chunk's records, unless it cannot be decompressed or its CRC does not match (counted)."""
    try:
        chunk = parse_chunk(content)
        records = chunk.decompressed()
    except Exception:
        rep.bad_chunks += 1
        return
    if chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
        rep.bad_chunks += 1
        return
    out.take_records(memoryview(records))
    rep.chunks += 1


def _take_partial_chunk(buf: memoryview, where: tuple[int, int], out: Recovered, rep: FileRepair) -> None:
    """The complete messages at the start of an uncompressed chunk cut off by the end of the file."""
    start, end = where
    partial: Chunk | None
    try:
        partial = parse_chunk(buf[start:end], complete=False)
    except (struct.error, McapFormatError, UnicodeDecodeError, IndexError):
        partial = None
    if partial is not None and partial.compression == "":
        rep.partial_chunk_messages, last = out.take_records(partial.records)
        rep.incomplete_bytes = len(partial.records) - last
