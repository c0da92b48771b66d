"""A channel's messages as bytes: log and publish times, and the data as one (n, width) array where it can be.

:func:`channel_frames` gathers every message of a channel (as :mod:`~halfcar_ros.bag.mcap_content`
located them) with one numpy indexing operation per chunk: the lengths, the times and the
payloads.  Messages of one length become the rows of a ``uint8`` array (the usual case: one layout
per topic), otherwise a list of byte strings.  They come in log-time order, messages of equal log
time in file order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import as_strided

from halfcar_ros.bag.mcap_content import ChannelData, U8Array
from halfcar_ros.bag.mcap_records import MESSAGE_DATA_OFFSET


def _gather(arr: U8Array, offsets: npt.NDArray[np.int64], at: int, width: int) -> U8Array:
    """Bytes [off+at, off+at+width) of every offset, as an (n, width) array (one fancy index)."""
    if width == 0:
        return np.empty((len(offsets), 0), dtype=np.uint8)
    n = arr.shape[0] - width + 1
    if n <= 0:
        raise ValueError("message record extends past its chunk")
    windows = as_strided(arr, shape=(n, width), strides=(arr.strides[0], arr.strides[0]), writeable=False)
    return np.ascontiguousarray(windows[offsets + at])


@dataclass
class Frames:
    """The messages of one channel: log and publish times, and their data as fixed-width rows or as blobs."""

    times: npt.NDArray[np.int64]
    frame: U8Array | None  # (n, width) if every message has the same length
    blobs: list[bytes] | None  # otherwise
    positions: npt.NDArray[np.int64]  # place in the file (chunk ordinal << 32 | offset): file order
    publish_times: npt.NDArray[np.int64]


def channel_frames(cd: ChannelData) -> Frames:
    """Every message of the channel ``cd`` in log-time order (equal log times: file order)."""
    times: list[npt.NDArray[np.int64]] = []
    published: list[npt.NDArray[np.int64]] = []
    positions: list[npt.NDArray[np.int64]] = []
    frames: list[U8Array] = []
    blobs: list[bytes] = []
    uniform = True
    width: int | None = None
    for arr, offsets, ordinal in cd.groups:
        positions.append((np.int64(ordinal) << np.int64(32)) | offsets)
        # one gather of whole records, sized by the first message (the usual case: one layout per topic)
        first = int(offsets[0])
        record = 9 + int.from_bytes(arr[first + 1 : first + 9].tobytes(), "little")
        if uniform and int(offsets.max()) + record <= arr.shape[0] and record >= MESSAGE_DATA_OFFSET:
            block = _gather(arr, offsets, 0, record)
            lengths = block[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64) - 22
            times.append(block[:, 15:23].copy().view("<u8")[:, 0].astype(np.int64))
            published.append(block[:, 23:31].copy().view("<u8")[:, 0].astype(np.int64))
        else:
            block = None
            lengths = _gather(arr, offsets, 1, 8).view("<u8")[:, 0].astype(np.int64) - 22
            times.append(_gather(arr, offsets, 15, 8).view("<u8")[:, 0].astype(np.int64))
            published.append(_gather(arr, offsets, 23, 8).view("<u8")[:, 0].astype(np.int64))
        if uniform and (lengths == lengths[0]).all() and (width is None or width == int(lengths[0])):
            width = int(lengths[0])
            if block is not None:
                frames.append(block[:, MESSAGE_DATA_OFFSET:])
            else:
                frames.append(_gather(arr, offsets, MESSAGE_DATA_OFFSET, width))
        else:
            if uniform:
                blobs = [bytes(r) for f in frames for r in f]
                uniform = False
            for off, n in zip(offsets.tolist(), lengths.tolist(), strict=True):
                blobs.append(arr[off + MESSAGE_DATA_OFFSET : off + MESSAGE_DATA_OFFSET + n].tobytes())
    if cd.singles:
        times.append(np.array([t for t, _, _, _ in cd.singles], dtype=np.int64))
        positions.append(np.array([p for _, _, p, _ in cd.singles], dtype=np.int64))
        published.append(np.array([pub for _, _, _, pub in cd.singles], dtype=np.int64))
        first_width = width if width is not None else len(cd.singles[0][1])
        if uniform and all(len(b) == first_width for _, b, _, _ in cd.singles):
            width = first_width
            frames.append(np.frombuffer(b"".join(b for _, b, _, _ in cd.singles), dtype=np.uint8).reshape(-1, width))
        else:
            if uniform:
                blobs = [bytes(r) for f in frames for r in f]
                uniform = False
            blobs.extend(b for _, b, _, _ in cd.singles)
    t = np.concatenate(times) if times else np.empty(0, dtype=np.int64)
    pos = np.concatenate(positions) if positions else np.empty(0, dtype=np.int64)
    pub = np.concatenate(published) if published else np.empty(0, dtype=np.int64)
    order = _time_order(t, pos)
    if order is not None:
        t = t[order]
        pos = pos[order]
        pub = pub[order]
    if uniform:
        frame = np.concatenate(frames) if frames else np.empty((0, width or 0), dtype=np.uint8)
        return Frames(t, frame[order] if order is not None else frame, None, pos, pub)
    if order is not None:
        blobs = [blobs[i] for i in order.tolist()]
    return Frames(t, None, blobs, pos, pub)


def _time_order(t: npt.NDArray[np.int64], pos: npt.NDArray[np.int64]) -> npt.NDArray[np.intp] | None:
    """The permutation that puts messages in log-time order, equal times in file order (None: they are)."""
    order = None
    if pos.size > 1 and (np.diff(pos) < 0).any():  # file order first (singles were appended last)
        order = np.argsort(pos, kind="stable")
    if t.size > 1 and (np.diff(t if order is None else t[order]) < 0).any():  # then log-time order
        order = np.lexsort((pos, t))
    return order
