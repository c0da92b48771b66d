"""Serialized ``Float64MultiArray`` messages of the graph's layouts: encode, and validate while decoding.

The nodes publish and subscribe CDR bytes (``publish(bytes)``, ``raw=True`` subscriptions): a row is
one ``struct.pack`` out and one ``struct.unpack_from`` in, so the hot paths work on tuples of floats
and never build a message object.  A received message is valid when its layout label and number of
values are the layout's and every value is finite; anything else raises
:class:`MessageRejectedError` with a short reason that the nodes count.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from struct import error as struct_error
from typing import Any

import numpy as np

from halfcar_ros.topics import FloatArray, TopicLayout, decode_float64_multi_array


class MessageRejectedError(ValueError):
    """A received message that is not valid; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class Codec:
    """Fast encode and validating decode of one layout's serialized messages (cached per layout).

    The CDR prefix (header, layout label, sizes) is compared in one ``startswith`` (and, only if that
    fails, as byte slices that skip the alignment padding, which serializers need not zero); the
    values are one ``struct.unpack_from``; finiteness is one ``sum``: ``s - s`` is 0.0 for a finite
    sum and NaN for any NaN or infinite value (a finite row whose sum overflows is checked value by
    value).
    """

    def __init__(self, layout: TopicLayout) -> None:
        self.layout = layout
        self.prefix = layout.cdr_prefix
        self.offset = len(self.prefix)
        self.width = self.offset + 8 * layout.size
        self.values_struct = struct.Struct(f"<{layout.size}d")
        self.segments = _segments(self.prefix, layout.cdr_prefix_mask.tolist())

    def encode(self, row: FloatArray) -> bytes:
        """Serialized message of a numpy row."""
        if row.dtype != np.float64 or row.shape != (self.layout.size,):
            return self.layout.encode(row)
        return self.prefix + row.tobytes()

    def encode_values(self, values: Sequence[float]) -> bytes:
        """Serialized message of ``values`` (exactly ``layout.size`` floats; ``struct.error`` otherwise)."""
        return self.prefix + self.values_struct.pack(*values)

    def decode(self, blob: bytes) -> FloatArray:
        """The row of a valid message as a new numpy array; :class:`MessageRejectedError` otherwise."""
        return np.array(self.decode_values(blob), dtype=np.float64)

    def decode_values(self, blob: bytes) -> tuple[float, ...]:
        """The values of a valid message; :class:`MessageRejectedError` otherwise."""
        if len(blob) == self.width and (
            blob.startswith(self.prefix) or all(blob[a:b] == ref for a, b, ref in self.segments)
        ):
            values: tuple[float, ...] = self.values_struct.unpack_from(blob, self.offset)
        else:
            values = self._decode_slow(blob)
        total = sum(values)
        if total - total != 0.0 and not all(map(math.isfinite, values)):
            layout = self.layout
            bad = [name for name, value in zip(layout.fields, values, strict=True) if not math.isfinite(value)]
            raise MessageRejectedError("non_finite", f"{layout.name}: non-finite value in {', '.join(bad)}")
        return values

    def _decode_slow(self, blob: bytes) -> tuple[float, ...]:
        """A message whose bytes are not the expected prefix: decoded in full, then checked."""
        layout = self.layout
        try:
            label, row = decode_float64_multi_array(bytes(blob))
        except (ValueError, UnicodeDecodeError, IndexError, struct_error) as exc:
            raise MessageRejectedError("malformed", f"{layout.name}: {exc}") from None
        if label != layout.label:
            shown = label if len(label) < 60 else label[:57] + "..."
            raise MessageRejectedError(
                "wrong_label", f"{layout.name}: layout label '{shown}', expected '{layout.label}'"
            )
        if row.shape != (layout.size,):
            raise MessageRejectedError("wrong_length", f"{layout.name}: {row.size} values, expected {layout.size}")
        return tuple(row.tolist())


def _segments(prefix: bytes, mask: list[bool]) -> tuple[tuple[int, int, bytes], ...]:
    """The runs of ``prefix`` that must match (``mask`` true), as ``(start, end, bytes)``."""
    segments: list[tuple[int, int, bytes]] = []
    i = 0
    while i < len(mask):
        if mask[i]:
            j = i
            while j < len(mask) and mask[j]:
                j += 1
            segments.append((i, j, prefix[i:j]))
            i = j
        else:
            i += 1
    return tuple(segments)


_CODECS: dict[str, Codec] = {}


def codec(layout: TopicLayout) -> Codec:
    """The cached :class:`Codec` of ``layout``."""
    found = _CODECS.get(layout.label)
    if found is None or found.layout != layout:
        found = _CODECS[layout.label] = Codec(layout)
    return found


def encode_row(layout: TopicLayout, row: FloatArray | Sequence[float]) -> bytes:
    """Serialized CDR bytes of one ``Float64MultiArray`` message of ``layout`` (publish with ``publish(bytes)``)."""
    return codec(layout).encode(np.asarray(row, dtype=np.float64))


def encode_values(layout: TopicLayout, values: Sequence[float]) -> bytes:
    """Serialized CDR bytes of one message of ``layout`` from a sequence of exactly ``layout.size`` floats."""
    return codec(layout).encode_values(values)


def decode_checked(layout: TopicLayout, blob: bytes) -> FloatArray:
    """Decode a serialized message of ``layout``; raise :class:`MessageRejectedError` unless it is valid."""
    return codec(layout).decode(blob)


def row_to_msg(layout: TopicLayout, row: FloatArray | Sequence[float]) -> Any:
    """A ``std_msgs/msg/Float64MultiArray`` message object of ``layout`` (for tests and tools)."""
    import array

    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=layout.label, size=layout.size, stride=layout.size)]
    msg.layout.data_offset = 0
    msg.data = array.array("d", np.asarray(row, dtype=np.float64).tobytes())
    return msg


def msg_to_row(layout: TopicLayout, msg: Any) -> FloatArray:
    """Validate a ``Float64MultiArray`` message object and return its values (raise :class:`MessageRejectedError`)."""
    dims = msg.layout.dim
    if not dims or dims[0].label != layout.label:
        raise MessageRejectedError("wrong_label", f"{layout.name}: layout label '{dims[0].label if dims else ''}'")
    row = np.array(msg.data, dtype=np.float64)
    if row.shape != (layout.size,):
        raise MessageRejectedError("wrong_length", f"{layout.name}: {row.size} values, expected {layout.size}")
    if not np.isfinite(row).all():
        raise MessageRejectedError("non_finite", f"{layout.name}: non-finite value")
    return row
