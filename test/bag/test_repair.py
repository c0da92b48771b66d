"""bag_repair: a recording killed with SIGKILL, or cut at any byte, becomes a valid bag with every complete message."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from halfcar_ros.bag.reader import load_bag
from halfcar_ros.bag.repair import repair_bag
from halfcar_ros.cli.bag_repair import main as bag_repair_main
from halfcar_ros.topics import CLOCK_TOPIC, STATE

ROOT = Path(__file__).resolve().parents[2]

WRITER = textwrap.dedent(
    """
    import os, sys, time
    import numpy as np
    from halfcar_ros.bag.writer import BagWriter
    from halfcar_ros.topics import STATE, CLOCK_TOPIC, CLOCK_TYPE, FLOAT64_MULTI_ARRAY, encode_clock

    out, report_fd = sys.argv[1], int(sys.argv[2])
    interval = float(sys.argv[3]) if len(sys.argv) > 3 else 1.0
    # chunks far larger than what 3.5 s fill: only the time-based flush puts data on disk
    bag = BagWriter(out, custom_data={"halfcar_ros.mode": "killed"}, flush_interval=interval, chunk_size=1 << 28)
    bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
    bag.add_topic(CLOCK_TOPIC, CLOCK_TYPE)
    os.write(report_fd, b"ready\\n")
    k = 0
    while True:
        row = np.full(STATE.size, k * 0.5)
        row[1] = k
        t = time.time_ns()
        bag.write(CLOCK_TOPIC, t, encode_clock(k * 1e-3))
        bag.write(STATE.name, t, STATE.encode(row))
        if k % 20 == 0:
            os.write(report_fd, f"{k} {time.time_ns()}\\n".encode())  # message k has been handed over
            time.sleep(0.002)
        k += 1
    """
)


def test_sigkill_loses_at_most_the_last_flush_interval(tmp_path):
    out = tmp_path / "killed"
    read_fd, write_fd = os.pipe()
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(out), str(write_fd), "1.0"], pass_fds=(write_fd,), env=env, cwd=tmp_path
    )
    os.close(write_fd)
    reports = os.fdopen(read_fd, "r")
    try:
        assert reports.readline().strip() == "ready"
        time.sleep(3.5)
        kill_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    progress = [tuple(map(int, line.split())) for line in reports.read().splitlines() if line.strip()]
    reports.close()
    assert progress, "the writer reported no progress"

    report = repair_bag(out)
    assert not report.files[0].complete and report.files[0].rewritten
    bag = load_bag(out)
    k = bag.topics[STATE.name]["k"]
    n = len(k)
    # every recovered message is exact, in order, and the recovered ones are a prefix of what was written
    assert np.array_equal(k, np.arange(n))
    expected = np.full((n, STATE.size), 0.5) * np.arange(n)[:, None]
    expected[:, 1] = np.arange(n)
    assert np.array_equal(bag.rows[STATE.name], expected)
    assert np.array_equal(bag.timestamps[STATE.name], bag.timestamps[CLOCK_TOPIC][:n])
    # every message handed to the writer a flush interval before the kill was recovered, give or take
    # the writing of the chunk (the host's stalls included): 2 intervals
    old_enough = [step for step, t in progress if t <= kill_ns - 2_000_000_000]
    assert old_enough, "the writer ran less than a flush interval"
    assert n > max(old_enough)
    assert n <= progress[-1][0] + 21  # nothing invented
    assert bag.custom_data == {"halfcar_ros.mode": "killed"}
    # the repaired bag opens with both independent readers
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert reader.message_count == bag.message_count
    with open(out / "killed_0.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == bag.message_count
    assert (out / "killed_0.mcap.incomplete").is_file()


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    from halfcar_ros.bag.writer import BagWriter
    from halfcar_ros.topics import COMMAND, FLOAT64_MULTI_ARRAY

    path = tmp_path_factory.mktemp("trunc") / "orig"
    rng = np.random.default_rng(5)
    written = []
    with BagWriter(path, custom_data={"x": "y"}, chunk_size=1500) as bag:
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
        bag.add_topic(COMMAND.name, FLOAT64_MULTI_ARRAY)
        for k in range(120):
            for layout in (STATE, COMMAND):
                row = rng.standard_normal(layout.size)
                blob = layout.encode(row)
                bag.write(layout.name, 1000 * k, blob)
                written.append((layout.name, blob))
    with open(path / "orig_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    return path, written, chunks


def _messages(path: Path) -> list[tuple[str, bytes]]:
    with open(path, "rb") as f:
        return [(ch.topic, m.data) for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def _messages_in(chunk) -> int:
    """Messages of a chunk, from its index entry: each MessageIndex record is 15 bytes + 16 per message."""
    return (chunk.message_index_length - 15 * len(chunk.message_index_offsets)) // 16


def test_truncated_at_arbitrary_bytes_is_repaired(tmp_path, small_bag):
    path, written, chunks = small_bag
    size = (path / "orig_0.mcap").stat().st_size
    assert sum(_messages_in(c) for c in chunks) == len(written)
    ends = [c.chunk_start_offset + c.chunk_length + c.message_index_length for c in chunks]
    cuts = sorted(
        {0, 3, 8, 20, 60, 200, size // 7, size // 3, size // 2, size - 500, size - 40, size - 1}
        | set(ends[:3])
        | {c.chunk_start_offset + 5 for c in chunks[1:3]}
        | {c.chunk_start_offset + c.chunk_length - 1 for c in chunks[3:5]}
    )
    for cut in cuts:
        bag = tmp_path / f"cut{cut}"
        shutil.copytree(path, bag)
        os.truncate(bag / "orig_0.mcap", cut)
        (bag / "metadata.yaml").unlink()
        report = repair_bag(bag)
        got = _messages(bag / "orig_0.mcap")
        # complete messages only, exact, in order: a prefix of what was written
        assert got == written[: len(got)], cut
        # every chunk that was complete before the cut is kept
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        assert len(got) >= sum(_messages_in(c) for c in complete), cut
        assert report.messages == len(got)
        loaded = load_bag(bag)
        assert loaded.message_count == len(got)
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert info["version"] == 9 and info["message_count"] == len(got)
        if cut > 200:
            assert info["custom_data"] == {"x": "y"}  # restored from the MCAP's metadata record


def test_complete_bag_is_left_unchanged(tmp_path, small_bag):
    path, _written, _chunks = small_bag
    bag = tmp_path / "complete"
    shutil.copytree(path, bag)
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    report = repair_bag(bag)
    assert not report.changed
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before


def test_complete_mcap_with_lost_metadata_gets_metadata_only(tmp_path, small_bag):
    path, written, _chunks = small_bag
    bag = tmp_path / "nometa"
    shutil.copytree(path, bag)
    mcap_before = (bag / "orig_0.mcap").read_bytes()
    (bag / "metadata.yaml").unlink()
    report = repair_bag(bag)
    assert report.metadata_rebuilt and not report.files[0].rewritten
    assert (bag / "orig_0.mcap").read_bytes() == mcap_before
    assert load_bag(bag).message_count == len(written)


def test_cli_reports_and_exit_codes(tmp_path, small_bag, capsys):
    path, _written, _chunks = small_bag
    bag = tmp_path / "cli"
    shutil.copytree(path, bag)
    os.truncate(bag / "orig_0.mcap", (bag / "orig_0.mcap").stat().st_size // 2)
    with pytest.raises(SystemExit) as done:
        bag_repair_main([str(bag)])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "recovered" in out and "bytes at the end" in out and "original kept as orig_0.mcap.incomplete" in out
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit) as done:
        bag_repair_main([str(empty)])
    assert done.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "not a bag" in err and len(err.splitlines()) == 1


def test_a_corrupt_chunk_in_a_complete_bag_is_refused_and_nothing_changes(tmp_path, make_reference, corrupt_copy):
    """One flipped byte in a chunk of a finished bag is damage, not a recording cut short: nothing "repaired"."""
    from halfcar_ros.bag.writer import BagError

    ref = make_reference(tmp_path / "c", n=40, chunk_size=4096)
    bad = corrupt_copy(ref.path, tmp_path / "bad")
    before = {p.name: p.read_bytes() for p in bad.iterdir()}
    with pytest.raises(BagError, match="corrupt chunk"):
        repair_bag(bad)
    assert {p.name: p.read_bytes() for p in bad.iterdir()} == before
