"""A channel's frames as typed numpy columns: ``Float64MultiArray`` rows, ``/clock`` and strings.

All messages of a ``Float64MultiArray`` topic share one CDR prefix, compared once for all rows
(skipping the alignment padding, which rclpy's serializer does not zero), and the float64 payload
is one ``view``; the layout (field names) comes from the label the messages carry.  Messages whose
layout differs fall back to :func:`halfcar_ros.topics.decode_float64_multi_array` one by one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from halfcar_ros.bag.frames import Frames
from halfcar_ros.topics import LAYOUTS, TopicLayout, decode_float64_multi_array, layout_for_label


def float64_rows(topic: str, fr: Frames) -> tuple[TopicLayout, npt.NDArray[np.float64]]:
    """The layout of a ``Float64MultiArray`` topic (from its label) and its (n, size) rows."""
    if fr.frame is not None and len(fr.frame):
        label, _ = decode_float64_multi_array(fr.frame[0].tobytes())
        layout = layout_for_label(topic, label)
        prefix = np.frombuffer(layout.cdr_prefix, dtype=np.uint8)
        mask = layout.cdr_prefix_mask
        width = prefix.size + 8 * layout.size
        if fr.frame.shape[1] == width and (fr.frame[:, : prefix.size][:, mask] == prefix[mask]).all():
            data = np.ascontiguousarray(fr.frame[:, prefix.size :]).view("<f8")
            return layout, data.astype(np.float64, copy=False).reshape(-1, layout.size)
    blobs = fr.blobs if fr.blobs is not None else [r.tobytes() for r in (fr.frame if fr.frame is not None else [])]
    if not blobs:
        layout = LAYOUTS.get(topic, TopicLayout(topic, ("t", "k"), "empty topic of unknown layout"))
        return layout, np.empty((0, layout.size))
    label0, _first = decode_float64_multi_array(blobs[0])
    layout = layout_for_label(topic, label0)
    rows = np.empty((len(blobs), layout.size), dtype=np.float64)
    for i, blob in enumerate(blobs):
        label, data = decode_float64_multi_array(blob)
        if label != label0 or data.shape != (layout.size,):
            raise ValueError(f"{topic}: message {i} has layout '{label}' ({data.size} values), expected '{label0}'")
        rows[i] = data
    return layout, rows


def clock_columns(fr: Frames) -> dict[str, npt.NDArray[Any]]:
    """``/clock`` (``rosgraph_msgs/msg/Clock``) as ``{"t" [s], "sec", "nanosec"}``."""
    if fr.frame is not None and (fr.frame.shape[1] >= 12 or len(fr.frame) == 0):
        f = fr.frame
        sec = np.ascontiguousarray(f[:, 4:8]).view("<i4")[:, 0] if len(f) else np.empty(0, np.int32)
        nsec = np.ascontiguousarray(f[:, 8:12]).view("<u4")[:, 0] if len(f) else np.empty(0, np.uint32)
    else:
        blobs = fr.blobs or []
        sec = np.array([int.from_bytes(b[4:8], "little", signed=True) for b in blobs], dtype=np.int32)
        nsec = np.array([int.from_bytes(b[8:12], "little") for b in blobs], dtype=np.uint32)
    return {"t": sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9, "sec": sec, "nanosec": nsec}


def string_column(fr: Frames) -> npt.NDArray[np.object_]:
    """``std_msgs/msg/String`` (e.g. ``/halfcar/status`` events): CDR header, uint32 length, text, NUL."""
    blobs = fr.blobs if fr.blobs is not None else [r.tobytes() for r in (fr.frame if fr.frame is not None else [])]
    out = np.empty(len(blobs), dtype=object)
    for i, b in enumerate(blobs):
        if len(b) < 8:
            raise ValueError(f"std_msgs/msg/String message {i} is truncated")
        n = int.from_bytes(b[4:8], "little")
        out[i] = b[8 : 8 + max(n - 1, 0)].decode("utf-8", errors="replace")
    return out
