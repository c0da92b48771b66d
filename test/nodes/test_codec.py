"""Encoding and validating decoding of the graph's serialized messages."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.nodes.codec import MessageRejectedError, codec, encode_row, encode_values
from halfcar_ros.topics import COMMAND, STATE, TopicLayout

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


DECODERS = {
    "decode": lambda layout, blob: codec(layout).decode(blob).tolist(),
    "decode_values": lambda layout, blob: list(codec(layout).decode_values(blob)),
}


@pytest.mark.parametrize("decoder", sorted(DECODERS))
def test_codec_accepts_valid_messages_exactly(decoder: str) -> None:
    decode = DECODERS[decoder]
    row = np.random.default_rng(7).normal(size=STATE.size) * 1e3
    blob = encode_row(STATE, row)
    assert decode(STATE, blob) == row.tolist()
    padded = _with_garbage_padding(STATE, blob)
    assert padded != blob and decode(STATE, padded) == row.tolist()
    huge = np.full(STATE.size, 1.5e308)  # finite, but the values' sum overflows to inf
    assert decode(STATE, encode_row(STATE, huge)) == huge.tolist()
    assert decode(STATE, _rclpy_message(STATE.label, row.tolist())) == row.tolist()


@pytest.mark.parametrize("decoder", sorted(DECODERS))
@pytest.mark.parametrize(
    ("case", "reason", "text"),
    [
        ("nan", "non_finite", "phi_dot"),
        ("inf", "non_finite", "z_c, phi_dot"),
        ("label", "wrong_label", "expected 't,k,u_f,u_r'"),
        ("length", "wrong_length", "3 values, expected 26"),
        ("truncated", "malformed", "/halfcar/state: "),
    ],
)
def test_codec_rejects_invalid_messages_with_the_reason(decoder: str, case: str, reason: str, text: str) -> None:
    decode = DECODERS[decoder]
    row = np.arange(STATE.size, dtype=np.float64)
    layout = STATE
    if case == "nan":
        row[STATE.index("phi_dot")] = np.nan
        blob = encode_row(STATE, row)
    elif case == "inf":
        row[STATE.index("z_c")] = np.inf
        row[STATE.index("phi_dot")] = -np.inf
        blob = encode_row(STATE, row)
    elif case == "label":
        blob, layout = encode_row(STATE, row), COMMAND
    elif case == "length":
        blob = _rclpy_message(STATE.label, [0.0, 1.0, 2.0])
    else:
        blob = encode_row(STATE, row)[:-9]
    with pytest.raises(MessageRejectedError, match=re.escape(text)) as info:
        decode(layout, blob)
    assert info.value.reason == reason


def test_encode_values_is_what_rclpy_deserializes() -> None:
    """``encode_values`` bytes are a valid Float64MultiArray to rclpy's own deserializer (independent reference)."""
    serialization = pytest.importorskip("rclpy.serialization")
    std_msgs = pytest.importorskip("std_msgs.msg")
    values = tuple(float(v) for v in np.linspace(-2.0, 3.0, COMMAND.size))
    blob = encode_values(COMMAND, values)
    assert blob == encode_row(COMMAND, np.array(values))
    msg = serialization.deserialize_message(blob, std_msgs.Float64MultiArray)
    assert tuple(msg.data) == values
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [(COMMAND.label, COMMAND.size, COMMAND.size)]
    with pytest.raises(struct.error):
        encode_values(COMMAND, values[:-1])


def _with_garbage_padding(layout: TopicLayout, blob: bytes) -> bytes:
    """``blob`` with every alignment-padding byte of the prefix set to garbage (serializers need not zero them)."""
    arr = np.frombuffer(blob, dtype=np.uint8).copy()
    pad = np.flatnonzero(~layout.cdr_prefix_mask)
    arr[pad[pad != 0]] = 0xA5  # byte 0 is the encapsulation kind
    return arr.tobytes()


def _rclpy_message(label: str, data: list[float]) -> bytes:
    """A Float64MultiArray serialized by rclpy (garbage in its padding, as rclpy leaves it)."""
    serialization = pytest.importorskip("rclpy.serialization")
    std_msgs = pytest.importorskip("std_msgs.msg")
    msg = std_msgs.Float64MultiArray()
    msg.layout.dim = [std_msgs.MultiArrayDimension(label=label, size=len(data), stride=len(data))]
    msg.data = data
    return bytes(serialization.serialize_message(msg))
