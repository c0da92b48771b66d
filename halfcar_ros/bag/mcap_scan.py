"""Walking an MCAP file's records from its start, tolerant of an end cut off by a crash.

:func:`scan` reads the top-level records without the summary, up to the first incomplete record
(a killed :class:`~halfcar_ros.bag.mcap_writer.McapWriter` leaves every chunk but possibly the
last intact); :func:`iter_chunk_records` walks the records inside a chunk.  The readers and
``bag_repair`` build on these.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from halfcar_ros.bag.mcap_records import (
    MAGIC,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    RECORD_PREFIX,
    McapFormatError,
    parse_header,
)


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
        opcode, length = RECORD_PREFIX.unpack_from(buf, pos)
        start = pos + 9
        end = start + length
        if opcode == 0 or opcode > OP_DATA_END:
            break
        if end > size:
            if opcode == OP_CHUNK:
                result.truncated_chunk = (start, size)
            break
        if opcode == OP_HEADER:
            result.header_profile, result.header_library = parse_header(buf[start:end])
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
        opcode, length = RECORD_PREFIX.unpack_from(view, pos)
        end = pos + 9 + length
        if end > size or opcode == 0 or opcode > OP_DATA_END:
            return
        yield opcode, pos + 9, end
        pos = end
