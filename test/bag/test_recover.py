"""recover: a file cut at any byte gives back exactly the messages written before the cut, in order."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from halfcar_ros.bag.mcap_records import OP_CHUNK
from halfcar_ros.bag.mcap_scan import scan
from halfcar_ros.bag.mcap_writer import McapWriter
from halfcar_ros.bag.recover import recover
from halfcar_ros.bag.repair_report import FileRepair


def _write(path, compression: str) -> list[bytes]:
    writer = McapWriter(path, chunk_size=600, compression=compression)
    writer.add_schema(1, "pkg/msg/X", "ros2msg", b"float64 x")
    writer.add_channel(1, 1, "/x", "cdr", {})
    writer.add_metadata("m", {"a": "b"})
    for k in range(80):
        writer.add_message(1, 1000 * k, k.to_bytes(2, "little") * (1 + k % 7))
    writer.finish()
    with open(path, "rb") as f:
        return [m.data for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)]


@pytest.mark.parametrize("compression", ["", "zstd"])
def test_a_file_cut_anywhere_gives_a_prefix_of_its_messages(tmp_path, compression: str) -> None:
    path = tmp_path / "x.mcap"
    written = _write(path, compression)  # read back by the mcap package: the reference
    data = path.read_bytes()
    seen = set()
    for cut in range(0, len(data), 7):
        rep = FileRepair("x.mcap", size=cut)
        rec = recover(memoryview(data[:cut]), rep)
        got = [m[4] for m in rec.messages]
        assert got == written[: len(got)], cut
        assert [m[2] for m in rec.messages] == [1000 * k for k in range(len(got))]
        assert not rep.complete and rep.bad_chunks == 0 and 0 <= rep.incomplete_bytes <= cut
        if compression:
            assert rep.partial_chunk_messages == 0  # a compressed chunk cut off cannot be read
        if got:
            assert list(rec.channels) == [1] and rec.schemas[1].name == "pkg/msg/X"
        seen.add(len(got))
    assert len(seen) > 5  # the cuts fell in many places
    rep = FileRepair("x.mcap", size=len(data))
    rec = recover(memoryview(data), rep)
    assert rep.complete and rep.incomplete_bytes == 0 and [m[4] for m in rec.messages] == written
    assert rec.metadata == [("m", {"a": "b"})]


def test_a_chunk_with_a_bad_crc_is_counted_and_dropped(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    written = _write(path, "")
    data = bytearray(path.read_bytes())
    chunks = [(start, end) for op, start, end in scan(memoryview(bytes(data))).records if op == OP_CHUNK]
    start, end = chunks[1]
    data[(start + end) // 2] ^= 0xFF  # inside the records of the second chunk
    rep = FileRepair("x.mcap", size=len(data))
    rec = recover(memoryview(bytes(data)), rep)
    assert rep.bad_chunks == 1
    got = [m[4] for m in rec.messages]
    assert rep.chunks == len(chunks) - 1
    assert 0 < len(got) < len(written)
    first = next(i for i, (a, b) in enumerate(zip(got, written, strict=False)) if a != b)
    assert first > 0  # the first chunk is intact; only the second chunk's messages are missing
    assert got == written[:first] + written[first + len(written) - len(got) :]
