"""scan and iter_chunk_records: a file cut at any byte reads as the complete records before the cut."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from halfcar_ros.bag.mcap_records import MAGIC, OP_CHUNK, OP_MESSAGE, McapFormatError, parse_chunk
from halfcar_ros.bag.mcap_scan import iter_chunk_records, scan
from halfcar_ros.bag.mcap_writer import McapWriter


@pytest.fixture(scope="module")
def mcap_bytes(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    path = tmp_path_factory.mktemp("scan") / "x.mcap"
    writer = McapWriter(path, chunk_size=700)
    writer.add_schema(1, "pkg/msg/X", "ros2msg", b"float64 x")
    writer.add_channel(1, 1, "/x", "cdr", {"k": "v"})
    writer.add_metadata("m", {"a": "b"})
    for k in range(60):
        writer.add_message(1, 1000 * k, bytes([k]) * (k % 9))
    writer.finish()
    return path.read_bytes()


def test_a_complete_file_has_its_footer_and_the_mcap_package_agrees(mcap_bytes: bytes, tmp_path) -> None:
    result = scan(memoryview(mcap_bytes))
    assert result.has_footer and result.has_data_end and result.incomplete_bytes == 0
    assert result.header_profile == "ros2" and result.header_library == "halfcar_ros.bag"
    chunks = [parse_chunk(memoryview(mcap_bytes)[s:e]) for op, s, e in result.records if op == OP_CHUNK]
    ours = [
        bytes(r.records[s + 22 : e]) for r in chunks for op, s, e in iter_chunk_records(r.records) if op == OP_MESSAGE
    ]
    (tmp_path / "x.mcap").write_bytes(mcap_bytes)
    with open(tmp_path / "x.mcap", "rb") as f:
        theirs = [m.data for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert ours == theirs and len(ours) == 60


def test_a_file_cut_anywhere_keeps_the_complete_records_before_the_cut(mcap_bytes: bytes) -> None:
    full = scan(memoryview(mcap_bytes)).records
    for cut in range(len(MAGIC) + 9 + 1, len(mcap_bytes)):
        result = scan(memoryview(mcap_bytes[:cut]))
        assert result.records == [r for r in full if r[2] <= cut], cut
        assert result.valid_end <= cut and not result.has_footer  # the footer's closing magic is cut off too
        cut_record = next((r for r in full if r[1] - 9 < cut < r[2]), None)
        if cut_record is not None and cut_record[0] == OP_CHUNK and cut >= cut_record[1]:
            assert result.truncated_chunk == (cut_record[1], cut), cut
        else:
            assert result.truncated_chunk is None, cut


def test_not_mcap_or_no_header_is_a_format_error(mcap_bytes: bytes) -> None:
    with pytest.raises(McapFormatError, match="magic"):
        scan(memoryview(b"PK\x03\x04" + mcap_bytes[4:]))
    with pytest.raises(McapFormatError, match="Header"):
        scan(memoryview(mcap_bytes[: len(MAGIC) + 3]))
