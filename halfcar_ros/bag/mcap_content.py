"""What one MCAP file of a bag holds, read for the loader without decoding a message.

:func:`read_mcap` walks the file's top-level records once and keeps its schemas, channels and
metadata and, per channel, where its messages are: each chunk's MessageIndex records give every
message's offset inside the chunk, so the loader (:mod:`~halfcar_ros.bag.frames`) gathers a
channel's messages with one numpy indexing operation.  Chunks without message indexes (other
writers) and messages outside chunks are parsed record by record.  A file that is not MCAP, cut
short or whose chunk CRC does not match is a :class:`~halfcar_ros.bag.writer.BagError`.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from halfcar_ros.bag.mcap_records import (
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_SCHEMA,
    Channel,
    Chunk,
    McapFormatError,
    Schema,
    parse_channel,
    parse_chunk,
    parse_message,
    parse_message_index,
    parse_metadata,
    parse_schema,
)
from halfcar_ros.bag.mcap_scan import ScanResult, iter_chunk_records, scan
from halfcar_ros.bag.writer import BagError

U8Array = npt.NDArray[np.uint8]


def scan_file(buf: memoryview, source: Path, allow_incomplete: bool = False) -> ScanResult:
    """The top-level records of an MCAP file; :class:`BagError` if it is malformed, or cut short
    (no footer) unless ``allow_incomplete``."""
    try:
        result = scan(buf)
    except McapFormatError as exc:
        raise BagError(source, str(exc)) from None
    if not result.has_footer and not allow_incomplete:
        raise BagError(source, "MCAP file has no footer (the recording was cut short); run bag_repair on the bag")
    return result


def checked_records(chunk: Chunk, source: Path, start: int, verify_crc: bool = True) -> bytes | memoryview:
    """A chunk's decompressed records, after its CRC (if it has one and ``verify_crc``) was checked."""
    try:
        records = chunk.decompressed()
    except McapFormatError as exc:
        raise BagError(source, str(exc)) from None
    if verify_crc and chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
        raise BagError(source, f"chunk at byte {start - 9}: CRC mismatch (corrupt file)")
    return records


@dataclass
class ChannelData:
    """Where a channel's messages are: indexed groups in chunks, and messages found one by one."""

    groups: list[tuple[U8Array, npt.NDArray[np.int64], int]] = field(default_factory=list)  # chunk, offsets, ordinal
    singles: list[tuple[int, bytes, int, int]] = field(default_factory=list)  # log, data, position, publish time


@dataclass
class McapContent:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    data: dict[int, ChannelData] = field(default_factory=dict)
    complete: bool = True


def read_mcap(buf: memoryview, source: Path, allow_incomplete: bool, verify_crc: bool = False) -> McapContent:
    """The content of the MCAP file in ``buf`` (``source`` names it in errors).

    A file without a footer is a :class:`BagError` unless ``allow_incomplete`` (then its complete
    records are read); ``verify_crc`` checks every chunk's CRC.
    """
    result = scan_file(buf, source, allow_incomplete)
    walk = _Walk(McapContent(complete=result.has_footer), source, verify_crc)
    for opcode, start, end in result.records:
        walk.record(opcode, buf[start:end], start)
    walk.end_chunk()
    return walk.out


class _Walk:
    """One pass over a file's top-level records: the chunk whose message indexes follow it, and the
    position in the file (chunk ordinal) that orders messages of equal log time."""

    def __init__(self, out: McapContent, source: Path, verify_crc: bool) -> None:
        self.out = out
        self.source = source
        self.verify_crc = verify_crc
        self.pending: tuple[U8Array, memoryview] | None = None  # current chunk: (array, records), until its indexes end
        self.indexed = False
        self.ordinal = 0  # position in the file of the current chunk (or top-level message), for the file order

    def record(self, opcode: int, content: memoryview, start: int) -> None:
        if opcode == OP_CHUNK:
            self.end_chunk()
            self._chunk(content, start)
        elif opcode == OP_MESSAGE_INDEX:
            if self.pending is not None:
                self._message_index(content)
        else:
            self.end_chunk()
            self._top_level(opcode, content)

    def end_chunk(self) -> None:
        """The current chunk's messages were not indexed: parse them record by record."""
        if self.pending is not None and not self.indexed:
            _parse_chunk_slow(self.pending[1], self.out, self.ordinal)
        self.pending = None

    def _chunk(self, content: memoryview, start: int) -> None:
        chunk = parse_chunk(content)
        self.ordinal += 1
        records = checked_records(chunk, self.source, start, self.verify_crc)
        self.pending = (np.frombuffer(records, dtype=np.uint8), memoryview(records))
        self.indexed = False
        # schemas / channels inside chunks (other writers) must be known before the indexes
        _collect_definitions(memoryview(records), self.out)

    def _message_index(self, content: memoryview) -> None:
        assert self.pending is not None
        cid, pairs = parse_message_index(content)
        if len(pairs) == 0:
            return
        if cid not in self.out.channels:
            raise BagError(self.source, f"message index of unknown channel {cid}")
        offsets = np.frombuffer(pairs, dtype="<u8").reshape(-1, 2)[:, 1].astype(np.int64)
        self.out.data.setdefault(cid, ChannelData()).groups.append((self.pending[0], offsets, self.ordinal))
        self.indexed = True

    def _top_level(self, opcode: int, content: memoryview) -> None:
        out = self.out
        if opcode == OP_METADATA:
            name, values = parse_metadata(content)
            out.metadata[name] = values
        elif opcode == OP_MESSAGE:
            self.ordinal += 1
            cid, _seq, log_time, pub, data = parse_message(content)
            out.data.setdefault(cid, ChannelData()).singles.append((log_time, bytes(data), self.ordinal << 32, pub))
        else:
            _add_definition(out, opcode, content)


def _add_definition(out: McapContent, opcode: int, content: memoryview) -> bool:
    """A schema or channel record into ``out`` (a later one of the same id replaces it); False for any other."""
    if opcode == OP_SCHEMA:
        s = parse_schema(content)
        out.schemas[s.id] = s
        return True
    if opcode == OP_CHANNEL:
        c = parse_channel(content)
        out.channels[c.id] = c
        return True
    return False


def _collect_definitions(records: memoryview, out: McapContent) -> None:
    """Schemas and channels stored inside a chunk (cheap check: only if the chunk starts with one)."""
    if len(records) == 0 or records[0] not in (OP_SCHEMA, OP_CHANNEL):
        return
    for opcode, start, end in iter_chunk_records(records):
        if not _add_definition(out, opcode, records[start:end]):
            break


def _parse_chunk_slow(records: memoryview, out: McapContent, ordinal: int) -> None:
    for opcode, start, end in iter_chunk_records(records):
        content = records[start:end]
        if opcode == OP_MESSAGE:
            cid, _seq, log_time, pub, data = parse_message(content)
            position = (ordinal << 32) | start
            out.data.setdefault(cid, ChannelData()).singles.append((log_time, bytes(data), position, pub))
        else:
            _add_definition(out, opcode, content)
