"""BagWriter: bags open with two independent readers (rosbags, mcap + mcap_ros2) and round-trip exactly."""

from __future__ import annotations

import json
import os
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_typestore

from halfcar_ros import __version__
from halfcar_ros.bag.mcap_scan import scan
from halfcar_ros.bag.metadata import TYPE_HASHES, QosProfile, run_custom_data
from halfcar_ros.bag.writer import BagError, BagWriter
from halfcar_ros.topics import CLOCK_TOPIC, CLOCK_TYPE, FLOAT64_MULTI_ARRAY, LAYOUTS, STATE, encode_clock


def bits(a: object) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def test_rosbags_anyreader_reads_every_field_exactly(reference):
    seen: dict[str, int] = {}
    with AnyReader([reference.path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert reader.message_count == len(reference.order)
        for con, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, con.msgtype)
            k = seen.get(con.topic, 0)
            seen[con.topic] = k + 1
            assert stamp == reference.stamps[con.topic][k]
            if con.topic == CLOCK_TOPIC:
                assert con.msgtype == CLOCK_TYPE
                assert msg.clock.sec * 10**9 + msg.clock.nanosec == round(reference.clock_t[k] * 1e9)
                continue
            layout = LAYOUTS[con.topic]
            assert con.msgtype == FLOAT64_MULTI_ARRAY
            assert len(msg.layout.dim) == 1
            dim = msg.layout.dim[0]
            got = (dim.label, dim.size, dim.stride, msg.layout.data_offset)
            assert got == (layout.label, layout.size, layout.size, 0)
            assert np.array_equal(bits(msg.data), bits(reference.rows[con.topic][k]))
    assert seen == {name: len(t) for name, t in reference.stamps.items()}


def test_mcap_ros2_decoder_reads_every_field_exactly(reference):
    seen: dict[str, int] = {}
    with open(reference.path / "ref_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(reference.order)
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        assert all(c.message_encoding == "cdr" for c in summary.channels.values())
        assert len(summary.chunk_indexes) > 1
        for _schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            k = seen.get(channel.topic, 0)
            seen[channel.topic] = k + 1
            assert message.log_time == reference.stamps[channel.topic][k]
            if channel.topic == CLOCK_TOPIC:
                assert msg.clock.sec * 10**9 + msg.clock.nanosec == round(reference.clock_t[k] * 1e9)
                continue
            layout = LAYOUTS[channel.topic]
            dim = msg.layout.dim[0]
            got = (dim.label, dim.size, dim.stride, msg.layout.data_offset)
            assert got == (layout.label, layout.size, layout.size, 0)
            assert np.array_equal(bits(msg.data), bits(reference.rows[channel.topic][k]))
    assert seen == {name: len(t) for name, t in reference.stamps.items()}


def test_messages_are_in_write_order(reference):
    with open(reference.path / "ref_0.mcap", "rb") as f:
        reader = make_reader(f)
        topics = [ch.topic for _s, ch, _m in reader.iter_messages(log_time_order=False)]
    assert topics == [t for t, _ in reference.order]


def test_metadata_yaml_is_rosbag2_version_9(reference):
    doc = yaml.safe_load((reference.path / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["ref_0.mcap"]
    assert info["message_count"] == len(reference.order)
    all_stamps = np.concatenate(list(reference.stamps.values()))
    assert info["starting_time"]["nanoseconds_since_epoch"] == all_stamps.min()
    assert info["duration"]["nanoseconds"] == all_stamps.max() - all_stamps.min()
    assert info["files"] == [
        {
            "path": "ref_0.mcap",
            "starting_time": {"nanoseconds_since_epoch": int(all_stamps.min())},
            "duration": {"nanoseconds": int(all_stamps.max() - all_stamps.min())},
            "message_count": len(reference.order),
        }
    ]
    assert info["ros_distro"] == "jazzy"
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {name: len(s) for name, s in reference.stamps.items()}
    for entry in info["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        assert tm["serialization_format"] == "cdr"
        qos = tm["offered_qos_profiles"]
        assert isinstance(qos, list) and len(qos) == 1  # version 9: structured, not a YAML string
        assert qos[0]["history"] == "keep_last" and qos[0]["reliability"] == "reliable"
        assert qos[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        assert tm["type_description_hash"].startswith("RIHS01_")


@pytest.mark.parametrize("msgtype", [FLOAT64_MULTI_ARRAY, CLOCK_TYPE])
def test_type_hashes_match_the_installed_jazzy_interfaces(msgtype):
    pkg, _, name = msgtype.split("/")
    path = Path(sys.prefix) / "share" / pkg / "msg" / f"{name}.json"
    assert path.is_file(), f"{path}: the Jazzy interface wheels install it"
    hashes = json.loads(path.read_text())["type_hashes"]
    assert TYPE_HASHES[msgtype] == next(h["hash_string"] for h in hashes if h["type_name"] == msgtype)


def test_rosbags_parses_qos_and_custom_data(reference):
    with Rosbag2Reader(reference.path) as reader:
        assert reader.storage.metadata.custom == reference.custom_data
        by_topic = {c.topic: c for c in reader.connections}
        qos = by_topic["/halfcar/state"].ext.offered_qos_profiles[0]
        assert qos.history.name == "KEEP_LAST" and qos.depth == 10
        assert qos.reliability.name == "RELIABLE" and qos.durability.name == "VOLATILE"
        assert by_topic[CLOCK_TOPIC].ext.offered_qos_profiles[0].depth == 1
        assert by_topic["/halfcar/state"].digest == TYPE_HASHES[FLOAT64_MULTI_ARRAY]


def test_mcap_channels_carry_qos_and_type_hash(reference):
    with open(reference.path / "ref_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    for ch in summary.channels.values():
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos[0]["reliability"] == "reliable"
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")


def test_custom_data_round_trips_with_package_version(tmp_path):
    custom = run_custom_data(params_yaml="/**:\n  ros__parameters: {}\n", controller="passive", mode="lockstep")
    with BagWriter(tmp_path / "b", custom_data=custom) as bag:
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
    info = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == custom
    assert custom["halfcar_ros.version"] == __version__
    assert info["message_count"] == 0


def test_custom_qos_is_recorded(tmp_path):
    qos = QosProfile(history="keep_all", depth=0, reliability="best_effort", durability="transient_local")
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY, qos=[qos])
    with Rosbag2Reader(tmp_path / "b") as reader:
        got = reader.connections[0].ext.offered_qos_profiles[0]
    names = (got.history.name, got.reliability.name, got.durability.name)
    assert names == ("KEEP_ALL", "BEST_EFFORT", "TRANSIENT_LOCAL")


def test_existing_directory_is_refused_and_untouched(tmp_path):
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(BagError, match="already exists") as err:
        BagWriter(out)
    assert "\n" not in str(err.value)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores permissions")
def test_unwritable_location_fails_at_open(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(BagError, match="not writable"):
            BagWriter(locked / "bag")
    finally:
        locked.chmod(0o700)


def test_unknown_topic_is_an_error(tmp_path):
    with BagWriter(tmp_path / "b") as bag, pytest.raises(BagError, match="add_topic"):
        bag.write("/nope", 0, b"")


def test_chunks_reach_the_file_within_the_flush_interval(tmp_path, monkeypatch):
    import halfcar_ros.bag.writer as writer

    now = [100.0]  # the writer's clock, moved by hand: a host's stall cannot add a flush
    monkeypatch.setattr(writer, "time", types.SimpleNamespace(monotonic=lambda: now[0]))
    bag = BagWriter(tmp_path / "b", flush_interval=0.05)
    bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
    blob = STATE.encode(np.zeros(STATE.size))
    for k in range(10):
        bag.write(STATE.name, k, blob)
        now[0] += 0.004
    data = (tmp_path / "b" / "b_0.mcap").read_bytes()
    assert sum(op == 0x06 for op, _s, _e in scan(memoryview(data)).records) == 0  # still in memory
    now[0] += 0.02  # 0.06 s after the chunk's first message
    bag.poll()  # a timer while no messages arrive
    data = (tmp_path / "b" / "b_0.mcap").read_bytes()
    assert sum(op == 0x06 for op, _s, _e in scan(memoryview(data)).records) == 1
    for k in range(10, 20):
        bag.write(STATE.name, k, blob)
    now[0] += 0.06
    bag.write(STATE.name, 20, blob)  # a write after the interval flushes too
    data = (tmp_path / "b" / "b_0.mcap").read_bytes()
    assert sum(op == 0x06 for op, _s, _e in scan(memoryview(data)).records) == 2
    bag.close()


def test_provisional_metadata_is_written_at_open(tmp_path):
    bag = BagWriter(tmp_path / "b", custom_data={"a": "1"})
    assert (tmp_path / "b" / "metadata.yaml").read_text().startswith("# PROVISIONAL")
    bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
    bag.poll()  # topics added since the last flush reach the provisional metadata at the next flush or poll
    text = (tmp_path / "b" / "metadata.yaml").read_text()
    assert text.startswith("# PROVISIONAL")
    info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    assert info["custom_data"] == {"a": "1"}
    assert [t["topic_metadata"]["name"] for t in info["topics_with_message_count"]] == [STATE.name]
    bag.close()
    assert not (tmp_path / "b" / "metadata.yaml").read_text().startswith("#")


def _garbage_padding(blob: bytes, mask: np.ndarray) -> bytes:
    """The CDR bytes with every alignment-padding byte (and the options) set to garbage, as rclpy leaves them."""
    arr = np.frombuffer(blob, dtype=np.uint8).copy()
    pad = np.flatnonzero(~mask)
    pad = pad[pad != 0]  # byte 0 is the encapsulation kind (CDR_LE header is 00 01)
    arr[pad] = 0xA5
    return arr.tobytes()


def test_garbage_in_cdr_padding_is_tolerated_by_all_readers(tmp_path):
    from halfcar_ros.bag.reader import load_bag

    rows = np.arange(3 * STATE.size, dtype=float).reshape(3, STATE.size)
    mask = STATE.cdr_prefix_mask
    blobs = [_garbage_padding(b, mask) for b in STATE.encode_many(rows)]
    assert blobs[0] != STATE.encode(rows[0])
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
        for k, b in enumerate(blobs):
            bag.write(STATE.name, k, b)
    assert np.array_equal(load_bag(tmp_path / "b").rows[STATE.name], rows)
    with AnyReader([tmp_path / "b"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        got = [reader.deserialize(raw, c.msgtype).data for c, _t, raw in reader.messages()]
    assert np.array_equal(np.array(got), rows)


def test_rclpy_serialized_messages_round_trip(tmp_path):
    """Bytes from rclpy's serializer (what a raw subscription delivers) are stored and decoded as is."""
    serialization = pytest.importorskip("rclpy.serialization")
    std_msgs = pytest.importorskip("std_msgs.msg")
    rosgraph = pytest.importorskip("rosgraph_msgs.msg")
    from halfcar_ros.bag.reader import load_bag

    rows = np.random.default_rng(3).standard_normal((5, STATE.size))
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
        bag.add_topic(CLOCK_TOPIC, CLOCK_TYPE)
        for k, row in enumerate(rows):
            msg = std_msgs.Float64MultiArray()
            msg.layout.dim = [std_msgs.MultiArrayDimension(label=STATE.label, size=STATE.size, stride=STATE.size)]
            msg.data = row.tolist()
            bag.write(STATE.name, k, serialization.serialize_message(msg))
            clock = rosgraph.Clock()
            clock.clock.sec, clock.clock.nanosec = k, 250_000_000
            raw = serialization.serialize_message(clock)
            assert raw == encode_clock(k + 0.25)
            bag.write(CLOCK_TOPIC, k, raw)
    loaded = load_bag(tmp_path / "b")
    assert np.array_equal(bits(loaded.rows[STATE.name]), bits(rows))
    assert np.array_equal(loaded.topics[CLOCK_TOPIC]["t"], np.arange(5) + 0.25)


def test_output_below_a_file_fails_at_open(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(BagError, match="not a directory") as err:
        BagWriter(tmp_path / "file" / "sub" / "bag")
    assert "\n" not in str(err.value)


def test_mcap_carries_rosbag2_serialized_metadata(reference):
    """rosbag2's MCAP plugin reads the 'rosbag2' Metadata record: the metadata map itself, unwrapped."""
    with open(reference.path / "ref_0.mcap", "rb") as f:
        records = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    inner = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    assert inner["version"] == 9 and inner["message_count"] == len(reference.order)
    assert inner["custom_data"] == reference.custom_data
    assert records["halfcar_ros.custom_data"] == reference.custom_data


def test_mcap_stream_reader_validates_every_crc_and_record(reference):
    """The mcap package's stream reader walks every record, checking chunk and summary CRCs."""
    from mcap.records import Chunk, DataEnd, Footer, MessageIndex, Statistics, SummaryOffset
    from mcap.stream_reader import StreamReader

    with open(reference.path / "ref_0.mcap", "rb") as f:
        records = list(StreamReader(f, emit_chunks=True, validate_crcs=True).records)
    kinds = {type(r) for r in records}
    assert {Chunk, MessageIndex, DataEnd, Statistics, SummaryOffset, Footer} <= kinds
    assert isinstance(records[-1], Footer)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert all(c.uncompressed_crc != 0 for c in chunks)


def test_summary_crc_follows_the_spec(reference):
    """Footer summary_crc = CRC32 of the summary section through the footer's summary_offset_start field."""
    import struct
    import zlib

    data = (reference.path / "ref_0.mcap").read_bytes()
    footer = len(data) - 8 - (1 + 8 + 20)
    assert data[footer] == 0x02 and data[-8:] == b"\x89MCAP0\r\n"
    summary_start, _offsets_start, crc = struct.unpack_from("<QQI", data, footer + 9)
    assert crc == zlib.crc32(data[summary_start : footer + 9 + 16])


def test_custom_data_updated_during_a_recording_is_in_the_bag_and_survives_a_crash(tmp_path):
    """The recorder adds the publishers of /halfcar/command as it sees them: the last value is in the
    closed bag (metadata.yaml and the MCAP record, read by rosbags and our reader) and, after a
    SIGKILL-like end, in the bag bag_repair rebuilds."""
    from halfcar_ros.bag.reader import load_bag
    from halfcar_ros.bag.repair import repair_bag

    for closed in (True, False):
        path = tmp_path / ("closed" if closed else "crashed")
        bag = BagWriter(path, custom_data=run_custom_data(controller="passive", extra={"who": "[]"}))
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
        bag.write(STATE.name, 1, STATE.encode(np.zeros(STATE.size)))
        bag.update_custom_data({"who": '["a"]'})
        bag.write(STATE.name, 2, STATE.encode(np.zeros(STATE.size)))
        bag.update_custom_data({"who": '["a", "b"]'})
        if closed:
            bag.close()
            with Rosbag2Reader(path) as reader:
                assert reader.storage.metadata.custom["who"] == '["a", "b"]'
        else:
            bag.flush()
            bag.abandon()
            (path / "metadata.yaml").unlink()  # as if the recorder died before its first metadata rewrite
            repair_bag(path)
        loaded = load_bag(path)
        assert loaded.custom_data["who"] == '["a", "b"]' and loaded.custom_data["halfcar_ros.controller"] == "passive"
        assert loaded.topics[STATE.name]["k"].size == 2
    with pytest.raises(BagError, match="closed"):
        bag.update_custom_data({"who": "x"})
