"""load_bag: equals rosbags' decoding on every field; self-describing layouts; other writers' bags."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.writer import CompressionType
from mcap.writer import Writer as McapPyWriter
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore

from halfcar_ros.bag.metadata import MESSAGE_DEFINITIONS
from halfcar_ros.bag.reader import load_bag
from halfcar_ros.bag.writer import BagError, BagWriter
from halfcar_ros.topics import (
    CLOCK_TOPIC,
    CLOCK_TYPE,
    COMMAND,
    FLOAT64_MULTI_ARRAY,
    LAYOUTS,
    STATE,
    TopicLayout,
    encode_clock,
)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def bits(a: object) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def rosbags_decode(path) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, np.ndarray]]:
    """Every topic decoded message by message with rosbags, keyed by the labels of the messages."""
    values: dict[str, list] = {}
    labels: dict[str, str] = {}
    stamps: dict[str, list[int]] = {}
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for con, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, con.msgtype)
            stamps.setdefault(con.topic, []).append(stamp)
            if con.msgtype == CLOCK_TYPE:
                values.setdefault(con.topic, []).append((msg.clock.sec, msg.clock.nanosec))
            else:
                labels[con.topic] = msg.layout.dim[0].label
                values.setdefault(con.topic, []).append(np.array(msg.data))
    out: dict[str, dict[str, np.ndarray]] = {}
    for topic, vals in values.items():
        if topic in labels:
            arr = np.array(vals)
            out[topic] = {name: arr[:, i] for i, name in enumerate(labels[topic].split(","))}
        else:
            sec = np.array([v[0] for v in vals])
            nsec = np.array([v[1] for v in vals])
            out[topic] = {"sec": sec, "nanosec": nsec}
    return out, {t: np.array(s) for t, s in stamps.items()}


def test_loader_equals_rosbags_on_every_field(reference):
    bag = load_bag(reference.path)
    expected, stamps = rosbags_decode(reference.path)
    assert set(bag.topics) == set(expected)
    for topic, fields in expected.items():
        assert np.array_equal(bag.timestamps[topic], stamps[topic]), topic
        for name, column in fields.items():
            got = bag.topics[topic][name]
            if topic == CLOCK_TOPIC:
                assert np.array_equal(got, column), name
            else:
                assert np.array_equal(bits(got), bits(column)), (topic, name)
        if topic != CLOCK_TOPIC:
            assert list(bag.topics[topic]) == list(LAYOUTS[topic].fields)
    assert bag.custom_data == reference.custom_data
    assert bag.metadata["version"] == 9
    assert bag.msgtypes["/halfcar/state"] == FLOAT64_MULTI_ARRAY
    assert bag.qos["/halfcar/state"][0].reliability == "reliable"
    assert bag.message_count == len(reference.order)


def test_clock_seconds(reference):
    clock = load_bag(reference.path).topics[CLOCK_TOPIC]
    assert np.array_equal(clock["sec"].astype(np.int64) * 10**9 + clock["nanosec"], np.rint(reference.clock_t * 1e9))
    assert np.allclose(clock["t"], reference.clock_t, rtol=0, atol=1e-9)


def test_topic_filter_and_single_mcap_file(reference):
    bag = load_bag(reference.path / "ref_0.mcap", topics=[STATE.name])
    assert list(bag.topics) == [STATE.name]
    assert np.array_equal(bits(bag.rows[STATE.name]), bits(reference.rows[STATE.name]))
    assert bag.custom_data == reference.custom_data  # from the MCAP's own metadata record


def test_layout_comes_from_the_label_not_the_code(tmp_path):
    custom = TopicLayout("/halfcar/state", ("t", "k", "extra_a", "extra_b"), "not the code's layout")
    other = TopicLayout("/somewhere/else", ("t", "k", "x"), "unknown topic")
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic(custom.name, FLOAT64_MULTI_ARRAY)
        bag.add_topic(other.name, FLOAT64_MULTI_ARRAY)
        bag.write(custom.name, 1, custom.encode([0.0, 0.0, 1.5, 2.5]))
        bag.write(other.name, 1, other.encode([0.0, 0.0, 7.0]))
    loaded = load_bag(tmp_path / "b")
    assert loaded.topics[custom.name]["extra_b"].tolist() == [2.5]
    assert loaded.topics[other.name]["x"].tolist() == [7.0]


def test_mixed_layouts_in_one_topic_are_an_error(tmp_path):
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
        bag.write(STATE.name, 1, STATE.encode(np.zeros(STATE.size)))
        bag.write(STATE.name, 2, COMMAND.encode(np.zeros(COMMAND.size)))
    with pytest.raises(BagError, match="layout"):
        load_bag(tmp_path / "b")


def test_zstd_and_lz4_chunks(tmp_path, make_reference):
    for compression in ("zstd", "lz4"):
        ref = make_reference(tmp_path / compression, n=50, chunk_size=2048, compression=compression)
        bag = load_bag(ref.path)
        expected, _stamps = rosbags_decode(ref.path)
        for topic in LAYOUTS:
            assert np.array_equal(bits(bag.rows[topic]), bits(ref.rows[topic]))
            assert np.array_equal(
                bits(bag.topics[topic]["z_rf" if topic.endswith("road") else "t"]),
                bits(expected[topic]["z_rf" if topic.endswith("road") else "t"]),
            )


def test_incomplete_bag_is_refused_with_a_hint(tmp_path):
    bag = BagWriter(tmp_path / "b")
    bag.add_topic(STATE.name, FLOAT64_MULTI_ARRAY)
    for k in range(10):
        bag.write(STATE.name, k, STATE.encode(np.full(STATE.size, float(k))))
    bag.flush()
    bag.write(STATE.name, 10, STATE.encode(np.full(STATE.size, 10.0)))  # still in memory when "killed"
    bag.abandon()
    with pytest.raises(BagError, match="bag_repair"):
        load_bag(tmp_path / "b")
    partial = load_bag(tmp_path / "b", allow_incomplete=True)
    assert partial.topics[STATE.name]["k"].tolist() == list(range(10))


def test_not_a_bag(tmp_path):
    with pytest.raises(BagError, match=r"metadata\.yaml"):
        load_bag(tmp_path)
    with pytest.raises(BagError, match="no such bag"):
        load_bag(tmp_path / "missing")


def test_bag_written_by_rosbags_writer_loads(tmp_path):
    """An independent writer (rosbags, rosbag2 version 9, MCAP storage)."""
    path = tmp_path / "rb"
    rows = np.random.default_rng(1).standard_normal((40, STATE.size))
    msgcls = TYPESTORE.types[FLOAT64_MULTI_ARRAY]
    dimcls = TYPESTORE.types["std_msgs/msg/MultiArrayDimension"]
    laycls = TYPESTORE.types["std_msgs/msg/MultiArrayLayout"]
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(STATE.name, FLOAT64_MULTI_ARRAY, typestore=TYPESTORE)
        for k, row in enumerate(rows):
            msg = msgcls(laycls([dimcls(STATE.label, STATE.size, STATE.size)], 0), row)
            writer.write(conn, 1000 + k, TYPESTORE.serialize_cdr(msg, FLOAT64_MULTI_ARRAY))
    bag = load_bag(path)
    assert np.array_equal(bits(bag.rows[STATE.name]), bits(rows))
    assert bag.timestamps[STATE.name].tolist() == list(range(1000, 1040))


def test_mcap_written_by_the_mcap_package_loads(tmp_path):
    """Another independent writer (the mcap package: zstd chunks, its own record placement)."""
    path = tmp_path / "x.mcap"
    rows = np.random.default_rng(2).standard_normal((30, COMMAND.size))
    with open(path, "wb") as f:
        w = McapPyWriter(f, chunk_size=256, compression=CompressionType.ZSTD)
        w.start("ros2", "test")
        sid = w.register_schema(FLOAT64_MULTI_ARRAY, "ros2msg", MESSAGE_DEFINITIONS[FLOAT64_MULTI_ARRAY].encode())
        cid = w.register_channel(COMMAND.name, "cdr", sid)
        sid2 = w.register_schema(CLOCK_TYPE, "ros2msg", MESSAGE_DEFINITIONS[CLOCK_TYPE].encode())
        cid2 = w.register_channel(CLOCK_TOPIC, "cdr", sid2)
        for k, blob in enumerate(COMMAND.encode_many(rows)):
            w.add_message(cid, 5 * k, blob, 5 * k)
            w.add_message(cid2, 5 * k, encode_clock(k * 0.5), 5 * k)
        w.finish()
    bag = load_bag(path)
    assert np.array_equal(bits(bag.rows[COMMAND.name]), bits(rows))
    assert np.array_equal(bag.topics[CLOCK_TOPIC]["t"], np.arange(30) * 0.5)


@pytest.mark.parametrize("chunked", [True, False])
def test_publish_times_come_with_their_messages_in_log_time_order(tmp_path, chunked):
    """Each message's publish time, as the mcap package reads it, beside its log time: from indexed
    chunks and from messages outside chunks (found one by one), and after a reorder by log time."""
    from mcap.reader import make_reader

    path = tmp_path / "p.mcap"
    rng = np.random.default_rng(3)
    rows = rng.standard_normal((40, COMMAND.size))
    log_times = rng.permutation(40) * 1000 + 10**6  # received out of order
    with open(path, "wb") as f:
        w = McapPyWriter(f, chunk_size=512, use_chunking=chunked)
        w.start("ros2", "test")
        sid = w.register_schema(FLOAT64_MULTI_ARRAY, "ros2msg", MESSAGE_DEFINITIONS[FLOAT64_MULTI_ARRAY].encode())
        cid = w.register_channel(COMMAND.name, "cdr", sid)
        for k, blob in enumerate(COMMAND.encode_many(rows)):
            w.add_message(cid, int(log_times[k]), blob, int(log_times[k]) - 7 - k)
        w.finish()
    with open(path, "rb") as f:
        expected = sorted((m.log_time, m.publish_time) for _s, _c, m in make_reader(f).iter_messages())
    bag = load_bag(path)
    assert bag.timestamps[COMMAND.name].tolist() == [t for t, _p in expected]
    assert bag.publish_times[COMMAND.name].tolist() == [p for _t, p in expected]
    order = np.argsort(log_times)
    assert np.array_equal(bits(bag.rows[COMMAND.name]), bits(rows[order]))


def test_string_topics_are_decoded_and_their_definition_is_looked_up(tmp_path):
    """std_msgs/msg/String (``/halfcar/status``): definition and hash from the installed package."""
    std_msgs = pytest.importorskip("std_msgs.msg")
    serialization = pytest.importorskip("rclpy.serialization")
    texts = ['{"event": "start"}', "", "ünïcode"]
    with BagWriter(tmp_path / "b") as bag:
        bag.add_topic("/halfcar/status", "std_msgs/msg/String")
        for k, text in enumerate(texts):
            bag.write("/halfcar/status", k, serialization.serialize_message(std_msgs.String(data=text)))
    assert load_bag(tmp_path / "b").topics["/halfcar/status"]["data"].tolist() == texts
    with AnyReader([tmp_path / "b"], default_typestore=TYPESTORE) as reader:  # checks the RIHS01 hash too
        got = [reader.deserialize(raw, c.msgtype).data for c, _t, raw in reader.messages()]
    assert got == texts


def test_benchmark_runs_and_reports_rates():
    from halfcar_ros.bench.bag import run_benchmark

    result = run_benchmark(steps=60, repeat=1)
    assert result["messages"] == 61 * 6
    assert result["load_msgs_per_s"] > 0 and result["rosbags_msgs_per_s"] > 0 and result["write_msgs_per_s"] > 0
    assert 0 < result["repair_recovered_messages"] <= result["messages"]


def test_a_corrupt_chunk_is_an_error_for_the_loader(tmp_path, make_reference, corrupt_copy):
    """One flipped byte in a chunk: never numbers read from damaged bytes (the player and bag_repair:
    test_stream.py, test_repair.py)."""
    ref = make_reference(tmp_path / "c", n=40, chunk_size=4096)
    bad = corrupt_copy(ref.path, tmp_path / "bad")
    with pytest.raises(BagError, match="CRC mismatch"):
        load_bag(bad)
    assert load_bag(ref.path).message_count == len(ref.order)
    assert load_bag(bad, verify_crc=False).message_count == len(ref.order)  # opting out reads the bytes as they are


def test_out_of_order_timestamps_across_overlapping_chunks(shuffled_bag):
    """Receive times need not be monotonic: the loader comes out in log-time order (the stream: test_stream.py)."""
    path, stamps, rows = shuffled_bag
    order = np.argsort(stamps)
    loaded = load_bag(path)
    assert np.array_equal(loaded.timestamps[STATE.name], stamps[order])
    assert np.array_equal(loaded.rows[STATE.name], rows[order])
