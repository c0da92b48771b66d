"""iter_raw_messages and verify_bag: a player's bytes, exactly as stored, in log-time order; damage found first."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from halfcar_ros.bag.reader import load_bag
from halfcar_ros.bag.stream import iter_raw_messages, verify_bag
from halfcar_ros.bag.writer import BagError
from halfcar_ros.topics import STATE


def test_iter_raw_messages_gives_the_bytes_in_time_order(reference):
    msgs = list(iter_raw_messages(reference.path))
    assert len(msgs) == len(reference.order)
    times = [t for _topic, t, _b in msgs]
    assert times == sorted(times)
    assert [topic for topic, _t, _b in msgs] == [t for t, _k in reference.order]  # equal stamps: write order
    state = [b for topic, _t, b in msgs if topic == STATE.name]
    assert state == STATE.encode_many(reference.rows[STATE.name])


def test_out_of_order_timestamps_across_overlapping_chunks(shuffled_bag):
    """Receive times need not be monotonic: the stream comes out in log-time order, as the mcap package reads it."""
    path, _stamps, _rows = shuffled_bag
    streamed = list(iter_raw_messages(path))
    with open(path / "b_0.mcap", "rb") as f:
        reference = [(ch.topic, m.log_time, m.data) for _s, ch, m in make_reader(f).iter_messages(log_time_order=True)]
    assert streamed == reference


def test_a_corrupt_chunk_is_an_error_for_the_player(tmp_path, make_reference, corrupt_copy):
    """One flipped byte in a chunk: verify_bag and the stream refuse it, never publish damaged bytes."""
    ref = make_reference(tmp_path / "c", n=40, chunk_size=4096)
    bad = corrupt_copy(ref.path, tmp_path / "bad")
    for read in (verify_bag, lambda path: list(iter_raw_messages(path))):
        with pytest.raises(BagError, match="CRC mismatch"):
            read(bad)
    assert verify_bag(ref.path) >= 2
    assert len(list(iter_raw_messages(ref.path))) == load_bag(ref.path).message_count == len(ref.order)
