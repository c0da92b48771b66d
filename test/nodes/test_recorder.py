"""recorder node: what it records equals what was published; SIGINT closes the bag, SIGKILL is repairable.

Domains 33-36 (this module's own), discovery OFF in one process, LOCALHOST across processes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from halfcar_ros.bag.reader import load_bag  # noqa: E402
from halfcar_ros.bag.repair import repair_bag  # noqa: E402
from halfcar_ros.nodes.parameters import flat_overrides  # noqa: E402
from halfcar_ros.nodes.qos import qos_for  # noqa: E402
from halfcar_ros.nodes.runner import make_executor, spin_until  # noqa: E402
from halfcar_ros.topics import CLOCK_TOPIC, STATE, STATUS_TOPIC, encode_clock  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _rows(n: int, offset: int = 0) -> np.ndarray:
    rows = np.random.default_rng(offset).standard_normal((n, STATE.size))
    rows[:, 1] = np.arange(offset, offset + n)
    rows[:, 0] = rows[:, 1] * 1e-3
    return rows


def _recorder(context: Any, out: Path, mode: str, **params: object) -> Any:
    """An in-process RecorderNode writing the bag ``out`` in ``mode``; ``params``: more of its parameters."""
    from halfcar_ros.nodes.recorder import RecorderNode

    return RecorderNode(
        context=context, parameter_overrides=flat_overrides({"output": str(out), "sim.mode": mode, **params})
    )


def test_inprocess_recording_equals_what_was_published(tmp_path, monkeypatch):
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray, String

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=33)
    out = tmp_path / "rec"
    recorder = source = executor = None
    try:
        recorder = _recorder(
            context,
            out,
            "lockstep",
            flush_interval=0.2,
            discovery_period=0.05,
            state_last=False,  # only /halfcar/state and /clock have publishers here
            reader_order=False,  # and no graph readers to come after
        )
        source = rclpy.create_node("source", context=context)
        qos = qos_for("lockstep")
        pub_state = source.create_publisher(Float64MultiArray, STATE.name, qos)
        pub_clock = source.create_publisher(Clock, CLOCK_TOPIC, qos)
        pub_status = source.create_publisher(String, "/halfcar/status_test", 10)
        pub_other = source.create_publisher(String, "/not_recorded", 10)
        executor = make_executor(context)
        executor.add_node(recorder)
        executor.add_node(source)
        rows = _rows(300)
        blobs = STATE.encode_many(rows)
        for k, blob in enumerate(blobs):  # published before the match: transient local delivers them
            pub_state.publish(blob)
            pub_clock.publish(encode_clock(k * 1e-3))
        assert spin_until(executor, lambda: "/halfcar/status_test" in recorder._subs, 10.0)
        assert spin_until(executor, lambda: pub_status.get_subscription_count() > 0, 10.0)
        pub_status.publish(String(data='{"event": "x"}'))
        pub_other.publish(String(data="no"))
        assert spin_until(
            executor,
            lambda: recorder.counts.get(STATE.name, 0) == 300 and recorder.counts.get("/halfcar/status_test", 0) == 1,
            20.0,
        ), recorder.counts
        recorder.finish()
    finally:
        for node in (recorder, source):
            if node is not None:
                node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.shutdown(context=context)
    bag = load_bag(out)
    assert np.array_equal(bag.rows[STATE.name], rows)
    assert np.array_equal(
        bag.topics[CLOCK_TOPIC]["sec"] * 10**9 + bag.topics[CLOCK_TOPIC]["nanosec"], np.arange(300) * 1_000_000
    )
    assert bag.topics["/halfcar/status_test"]["data"].tolist() == ['{"event": "x"}']
    assert "/not_recorded" not in bag.topics

    qos = bag.qos[STATE.name][0]
    # as the rmw reports the offered profile (Fast DDS: history unknown, depth 0), as rosbag2 records it
    assert (qos.reliability, qos.durability) == ("reliable", "transient_local"), qos
    assert bag.custom_data["halfcar_ros.mode"] == "lockstep"
    assert "halfcar_ros.params" in bag.custom_data and "halfcar_ros.version" in bag.custom_data
    ts = bag.timestamps[STATE.name]
    assert abs(ts[0] - time.time_ns()) < 600e9, qos  # wall-clock receive times
    _two_independent_readers_agree(out, rows)


def _two_independent_readers_agree(out: Path, rows: np.ndarray) -> None:
    """The live recording opens with rosbags' AnyReader and with mcap + mcap_ros2, every state field bit-exact."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    def bits(a: object) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)

    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        states = [reader.deserialize(raw, con.msgtype) for con, _, raw in reader.messages() if con.topic == STATE.name]
    assert [m.layout.dim[0].label for m in states] == [STATE.label] * len(rows)
    assert np.array_equal(bits([m.data for m in states]), bits(rows))
    (mcap_file,) = out.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        decoded = [
            msg
            for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
            if channel.topic == STATE.name
        ]
    assert np.array_equal(bits([list(m.data) for m in decoded]), bits(rows))


def _env(domain: int) -> dict[str, str]:
    return {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
    }


def _start_recorder(out: Path, domain: int, mode: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "halfcar_ros.nodes.recorder", "--ros-args",
         "-p", f"output:={out}", "-p", f"sim.mode:={mode}", "-p", "flush_interval:=1.0",
         "-p", "state_last:=false", "-p", "reader_order:=false"],  # only /halfcar/state is published here
        env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def _publish_from_this_process(domain: int, mode: str, n: int, monkeypatch) -> tuple[np.ndarray, float]:
    """Publish n state rows once the recorder (another process) matched; return rows and the last publish time."""
    from std_msgs.msg import Float64MultiArray

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("source", context=context)
    try:
        pub = node.create_publisher(Float64MultiArray, STATE.name, qos_for(mode))
        deadline = time.monotonic() + 120
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.get_subscription_count() > 0, "the recorder never subscribed"
        time.sleep(1.0)  # matching completes on both sides (volatile QoS: nothing before the match)
        rows = _rows(n)
        for k, blob in enumerate(STATE.encode_many(rows)):
            pub.publish(blob)
            if k % 10 == 9:
                time.sleep(0.005)  # about the graph's rate, within the realtime history depth
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        return rows, time.time_ns()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_sigint_closes_the_bag_completely(tmp_path, monkeypatch):
    out = tmp_path / "sigint"
    proc = _start_recorder(out, 34, "realtime")
    try:
        rows, _t = _publish_from_this_process(34, "realtime", 500, monkeypatch)
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, output
    assert not (out / "metadata.yaml").read_text().startswith("#")  # final, not provisional
    bag = load_bag(out)  # refuses incomplete bags
    assert np.array_equal(bag.rows[STATE.name], rows)


def _flushed_states(out: Path) -> int:
    """States in the complete chunks of a bag being written (0 before its file has one)."""
    from halfcar_ros.bag.writer import BagError

    try:
        bag = load_bag(out, topics=[STATE.name], allow_incomplete=True)
    except (BagError, OSError, ValueError):  # a chunk being written
        return 0
    return int(bag.rows[STATE.name].shape[0]) if STATE.name in bag.rows else 0


def test_sigkill_then_bag_repair_recovers_everything_older_than_the_last_flush(tmp_path, monkeypatch):
    out = tmp_path / "sigkill"
    proc = _start_recorder(out, 35, "realtime")
    try:
        rows, published_ns = _publish_from_this_process(35, "realtime", 500, monkeypatch)
        # until the file's complete chunks hold all 500 (a flush_interval after the last message, or
        # later on a loaded machine): what was flushed must survive the SIGKILL
        deadline = time.monotonic() + 120
        while _flushed_states(out) < 500:
            assert time.monotonic() < deadline, f"{_flushed_states(out)} of 500 states flushed after 120 s"
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    report = repair_bag(out)
    assert report.files[0].rewritten
    bag = load_bag(out)
    assert np.array_equal(bag.rows[STATE.name], rows)  # all of them: older than the last flush
    assert published_ns > 0


def test_existing_output_directory_exits_2_with_one_line(tmp_path):
    out = tmp_path / "exists"
    out.mkdir()
    result = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.nodes.recorder", "--ros-args", "-p", f"output:={out}"],
        env=_env(36), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    err = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(err) == 1 and "already exists" in err[0], result.stderr
    assert list(out.iterdir()) == []


def test_finish_records_what_is_still_queued(tmp_path, monkeypatch):
    """Acknowledged but not yet delivered messages (the executor did not spin) are recorded at close."""
    from std_msgs.msg import Float64MultiArray

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=37)
    out = tmp_path / "drain"
    recorder = source = None
    try:
        recorder = _recorder(context, out, "realtime", state_last=False, reader_order=False)
        source = rclpy.create_node("source", context=context)
        pub = source.create_publisher(Float64MultiArray, STATE.name, qos_for("realtime"))
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.5)
        rows = _rows(50)
        for blob in STATE.encode_many(rows):
            pub.publish(blob)
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        recorder.finish()  # never spun: everything comes from the drain
        # the 50 states, and the recorder's own status event ("recording"), which it records too
        assert recorder.extra.get("drained_at_close") == 50 + recorder.counts.get(STATUS_TOPIC, 0)
    finally:
        for node in (recorder, source):
            if node is not None:
                node.destroy_node()
        rclpy.shutdown(context=context)
    assert np.array_equal(load_bag(out).rows[STATE.name], rows)


def _state_gate(context, out: Path, complete: bool, match_timeout: float) -> tuple[list[str], dict]:
    """One recorder with state_last; publishers of every topic but the states' (``complete``) or of some."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, ROAD

    # reader_order off: the readers-first gates are tested on their own
    recorder = _recorder(
        context, out, "lockstep", discovery_period=0.05, match_timeout=match_timeout, reader_order=False
    )
    source = rclpy.create_node(f"source_{out.name}", context=context)
    executor = make_executor(context)
    try:
        executor.add_node(recorder)
        executor.add_node(source)
        qos = qos_for("lockstep")
        state_pub = source.create_publisher(Float64MultiArray, STATE.name, qos)
        pubs = [source.create_publisher(Float64MultiArray, t.name, qos) for t in (ROAD, COMMAND, CONTROLLER_STATE)]
        unmatched_before: list[str] = []
        if complete:
            assert not spin_until(executor, lambda: state_pub.get_subscription_count() > 0, 1.0)
            unmatched_before = recorder.unmatched_topics()
            pubs += [
                source.create_publisher(Float64MultiArray, POWER.name, qos),
                source.create_publisher(Clock, CLOCK_TOPIC, qos),
            ]
        assert spin_until(executor, lambda: state_pub.get_subscription_count() > 0, 20.0)
        assert recorder.unmatched_topics() == ([] if complete else [POWER.name, CLOCK_TOPIC])
        recorder.finish()
        return unmatched_before, dict(recorder.extra)
    finally:
        executor.shutdown()
        source.destroy_node()
        recorder.destroy_node()


def test_state_is_subscribed_last_once_every_other_topic_has_a_publisher(tmp_path, monkeypatch):
    """state_last: no /halfcar/state subscription (so a plant would not start) until road, command,
    controller_state, power and /clock all have publishers; then it subscribes at once.
    With topics missing, it subscribes after match_timeout (and warns which)."""
    from halfcar_ros.topics import POWER

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=38)
    try:
        before, extra = _state_gate(context, tmp_path / "complete", complete=True, match_timeout=30.0)
        assert before == [POWER.name, CLOCK_TOPIC]
        assert extra["state_subscribed_after_s"] < 30.0
        _, extra = _state_gate(context, tmp_path / "partial", complete=False, match_timeout=0.3)
        assert extra["state_subscribed_after_s"] >= 0.3
    finally:
        rclpy.shutdown(context=context)


def test_reader_order_the_recorder_subscribes_after_the_graphs_own_readers(tmp_path, monkeypatch):
    """reader_order: /halfcar/command and /halfcar/road only after the plant's readers of them are
    there, /halfcar/state only after the controller's and the power monitor's (a writer hands a
    sample to its readers in the order it matched them: the recorder must not come first)."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, ROAD

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=40)
    qos = qos_for("lockstep")
    nodes = []
    try:
        recorder = _recorder(context, tmp_path / "order", "lockstep")
        nodes.append(recorder)
        executor = make_executor(context)
        executor.add_node(recorder)
        source = rclpy.create_node("source", context=context)
        nodes.append(source)
        pubs = {
            layout.name: source.create_publisher(Float64MultiArray, layout.name, qos)
            for layout in (ROAD, STATE, COMMAND, CONTROLLER_STATE, POWER)
        }
        pubs[CLOCK_TOPIC] = source.create_publisher(Clock, CLOCK_TOPIC, qos)
        subscribed = lambda topic: pubs[topic].get_subscription_count() > 0  # noqa: E731
        assert spin_until(executor, lambda: subscribed(CONTROLLER_STATE.name) and subscribed(POWER.name), 10.0)
        assert not spin_until(executor, lambda: any(map(subscribed, (COMMAND.name, ROAD.name, STATE.name))), 1.0)

        def reader(name: str, topic: str) -> None:
            node = rclpy.create_node(name, context=context)
            nodes.append(node)
            node.create_subscription(Float64MultiArray, topic, lambda _m: None, qos, raw=True)

        reader("plant_simulator", COMMAND.name)
        assert spin_until(executor, lambda: pubs[COMMAND.name].get_subscription_count() == 2, 10.0)
        assert not subscribed(ROAD.name) and not subscribed(STATE.name)
        reader("plant_simulator_poll", ROAD.name)
        assert spin_until(executor, lambda: pubs[ROAD.name].get_subscription_count() == 2, 10.0)
        reader("controller", STATE.name)
        assert not spin_until(executor, lambda: pubs[STATE.name].get_subscription_count() > 1, 1.0)
        reader("power_monitor_poll", STATE.name)
        assert spin_until(executor, lambda: pubs[STATE.name].get_subscription_count() == 3, 10.0)
        assert recorder.unmatched_topics() == []
        executor.shutdown()
        recorder.finish()
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.shutdown(context=context)


def test_taken_messages_are_written_in_order_of_reception_with_the_receive_time(tmp_path, monkeypatch):
    """The recorder takes its readers in batches (take_period); within a batch the messages of all
    topics go into the file in the order they were received, stamped with the middleware's receive
    time (wall clock), each topic's order kept (the second reader here: the mcap library, file order),
    and with the publisher's source time stamp as publish time."""
    from mcap.reader import make_reader
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.topics import COMMAND

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=41)
    out = tmp_path / "order"
    recorder = source = None
    try:
        recorder = _recorder(context, out, "lockstep", state_last=False, reader_order=False)
        source = rclpy.create_node("source", context=context)
        qos = qos_for("lockstep")
        pubs = [source.create_publisher(Float64MultiArray, t.name, qos) for t in (STATE, COMMAND)]
        deadline = time.monotonic() + 20
        while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < deadline:
            time.sleep(0.02)
        started = time.time_ns()
        states, commands = _rows(20), np.arange(20 * COMMAND.size, dtype=float).reshape(20, COMMAND.size)
        for state, command in zip(STATE.encode_many(states), COMMAND.encode_many(commands), strict=True):
            pubs[0].publish(state)
            pubs[1].publish(command)
            time.sleep(0.001)
        assert all(p.wait_for_all_acked(rclpy.duration.Duration(seconds=10)) for p in pubs)
        # never spun: one batch (and the recorder's own "recording" status event)
        assert recorder.take_all() == 40 + recorder.counts.get(STATUS_TOPIC, 0)
        ended = time.time_ns()
        recorder.finish()
    finally:
        for node in (recorder, source):
            if node is not None:
                node.destroy_node()
        rclpy.shutdown(context=context)
    with open(next(out.glob("*.mcap")), "rb") as f:
        in_file = [
            (ch.topic, m.log_time, m.publish_time)
            for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)
            if ch.topic != STATUS_TOPIC
        ]
    assert [topic for topic, _t, _p in in_file] == [STATE.name, COMMAND.name] * 20  # interleaved as received
    stamps = [t for _topic, t, _p in in_file]
    assert stamps == sorted(stamps) and started <= stamps[0] and stamps[-1] <= ended
    published = [p for _topic, _t, p in in_file]
    assert published == sorted(published) and started <= published[0]
    assert all(p < t for _topic, t, p in in_file)  # written before it was received (not the log time again)
    state_published = np.array(published[::2])
    assert (np.diff(state_published) >= 1_000_000).all()  # the publisher slept 1 ms between states
    bag = load_bag(out)
    assert np.array_equal(bag.rows[STATE.name], states)
    assert bag.publish_times[STATE.name].tolist() == published[::2]
    assert bag.timestamps[COMMAND.name].tolist() == stamps[1::2]
