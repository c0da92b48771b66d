"""A bag's messages as raw CDR bytes for a player: checked whole first, then streamed in log-time order.

:func:`verify_bag` checks that every MCAP file is complete and every chunk's CRC matches, so a
player fails before it publishes anything; :func:`iter_raw_messages` then yields (topic, log time,
bytes) chunk by chunk, for rclpy publishers of serialized messages.
"""

from __future__ import annotations

import mmap
import os
import struct
from collections.abc import Iterator, Sequence
from pathlib import Path

from halfcar_ros.bag.bag_files import bag_files
from halfcar_ros.bag.mcap_content import checked_records, scan_file
from halfcar_ros.bag.mcap_records import (
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    McapFormatError,
    parse_channel,
    parse_chunk,
    parse_message,
)
from halfcar_ros.bag.mcap_scan import iter_chunk_records
from halfcar_ros.bag.writer import BagError


def verify_bag(path: str | os.PathLike[str]) -> int:
    """Check that every MCAP file of a bag is complete and every chunk's CRC matches; the number of
    chunks checked.  :class:`BagError` (one line) otherwise: for a player, before it publishes anything."""
    _bag_dir, _info, files = bag_files(path)
    checked = 0
    for file in files:
        with open(file, "rb") as f:
            if os.fstat(f.fileno()).st_size == 0:
                raise BagError(file, "empty MCAP file")
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            buf = memoryview(mm)
            result = scan_file(buf, file)
            for opcode, start, end in result.records:
                if opcode == OP_CHUNK:
                    try:
                        chunk = parse_chunk(buf[start:end])
                    except (IndexError, struct.error, UnicodeDecodeError, McapFormatError) as exc:
                        raise BagError(file, f"corrupt MCAP file ({type(exc).__name__}: {exc})") from None
                    checked_records(chunk, file, start)
                    checked += 1
            del buf
        finally:
            try:
                mm.close()
            except BufferError:
                pass
    return checked


def iter_raw_messages(
    path: str | os.PathLike[str], topics: Sequence[str] | None = None
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time [ns], CDR bytes) of every message of a complete bag, in log-time order.

    Messages with equal log times keep their order in the file (the order they were written).
    Streams chunk by chunk (memory: the chunks whose time ranges overlap, one chunk for bags
    written by :class:`BagWriter`), for a player: the bytes go straight to an rclpy publisher of
    the serialized message.  ``topics`` restricts the output to those topics.
    """
    _bag_dir, _info, files = bag_files(path)
    wanted = set(topics) if topics is not None else None
    for file in files:
        with open(file, "rb") as f:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            yield from _stream_file(memoryview(mm), file, wanted)
        finally:
            try:
                mm.close()
            except BufferError:
                pass


def _stream_file(buf: memoryview, file: Path, wanted: set[str] | None) -> Iterator[tuple[str, int, bytes]]:
    result = scan_file(buf, file)
    topic_of: dict[int, str] = {}
    pending: list[tuple[int, int, str, bytes]] = []  # (log time, position, topic, data)
    pending_end = -1

    def take(records: memoryview, ordinal: int) -> list[tuple[int, int, str, bytes]]:
        out = []
        for opcode, start, end in iter_chunk_records(records):
            if opcode == OP_MESSAGE:
                cid, _seq, log_time, _pub, data = parse_message(records[start:end])
                topic = topic_of.get(cid)
                if topic is not None and (wanted is None or topic in wanted):
                    out.append((log_time, (ordinal << 32) | start, topic, bytes(data)))
            elif opcode == OP_CHANNEL:
                c = parse_channel(records[start:end])
                topic_of[c.id] = c.topic
        return out

    ordinal = 0
    for opcode, start, end in result.records:
        content = buf[start:end]
        if opcode == OP_CHANNEL:
            c = parse_channel(content)
            topic_of[c.id] = c.topic
            continue
        if opcode == OP_CHUNK:
            chunk = parse_chunk(content)
            first = chunk.start_time
            ordinal += 1
            batch = take(memoryview(checked_records(chunk, file, start)), ordinal)
        elif opcode == OP_MESSAGE:
            ordinal += 1
            batch = take(buf[start - 9 : end], ordinal)
            first = batch[0][0] if batch else pending_end
        else:
            continue
        if pending and first >= pending_end:  # nothing later can precede what is pending
            pending.sort(key=lambda e: (e[0], e[1]))
            for t, _p, topic, data in pending:
                yield topic, t, data
            pending = []
        pending.extend(batch)
        if batch:
            pending_end = max(pending_end, max(e[0] for e in batch))
    pending.sort(key=lambda e: (e[0], e[1]))
    for t, _p, topic, data in pending:
        yield topic, t, data
