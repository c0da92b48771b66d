"""bag_player: a recorded run's /halfcar/state played into a fresh power_monitor gives the recorded power back.

The oracle is the bag itself: ``simulate`` (offline, no ROS) writes /halfcar/state and the
/halfcar/power it computed (vectorised, same formulas); the live power_monitor node, fed only the
played state, must publish the same power rows.  Also: rate 1.0 takes the recorded time, rate 0 is
faster, the topic filter and the start offset select exactly the right messages (byte for byte,
in order), /clock is generated from the rows' sim time, and bad parameters exit 2 with one line.

Domains 100-104 (this module's own), discovery OFF in one process, LOCALHOST across processes.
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
from halfcar_ros.bag.record import write_run  # noqa: E402
from halfcar_ros.bag.stream import iter_raw_messages  # noqa: E402
from halfcar_ros.core.params import load_params, read_params_file  # noqa: E402
from halfcar_ros.core.simulation import simulate  # noqa: E402
from halfcar_ros.nodes.parameters import flat_overrides  # noqa: E402
from halfcar_ros.nodes.runner import make_executor, spin_until  # noqa: E402
from halfcar_ros.topics import CLOCK_TOPIC, POWER, STATE, decode_clock, decode_rows  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "halfcar.yaml"


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1 s composite run recorded by the offline simulation (1001 state and power rows)."""
    params = load_params(CONFIG, overrides={"sim.duration": 1.0, "controller.algorithm": "composite"})
    out = tmp_path_factory.mktemp("player") / "run"
    write_run(simulate(params), out)
    return out


class Collector:
    """Raw subscriptions that keep every received message's bytes and receive time."""

    def __init__(self, context: Any, topics: dict[str, Any], qos: Any) -> None:
        self.node = rclpy.create_node("collector", context=context)
        self.blobs: dict[str, list[bytes]] = {t: [] for t in topics}
        self.times: dict[str, list[float]] = {t: [] for t in topics}
        self.subs = [
            self.node.create_subscription(cls, topic, self._callback(topic), qos, raw=True)
            for topic, cls in topics.items()
        ]

    def _callback(self, topic: str) -> Any:
        def on_message(blob: bytes) -> None:
            self.blobs[topic].append(bytes(blob))
            self.times[topic].append(time.monotonic())

        return on_message


def _reader_qos() -> Any:
    """Reliable, transient local, deep: the graph's offer (topics.GRAPH_QOS), so a reader that matches late
    still receives everything published before (discovery across processes takes a while)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=5000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def _player(context: Any, bag: Path, **params: object) -> Any:
    from halfcar_ros.nodes.bag_player import BagPlayerNode

    values: dict[str, object] = {"bag": str(bag), "wait_for_subscribers": 1, "wait_timeout": 60.0, **params}
    return BagPlayerNode(context=context, parameter_overrides=flat_overrides(values))  # type: ignore[arg-type]


@pytest.fixture
def ros_context(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> Any:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=request.param)
    nodes: list[Any] = []
    yield context, nodes
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=context)


@pytest.mark.parametrize("ros_context", [100], indirect=True)
def test_played_state_into_fresh_power_monitor_gives_recorded_power(run_bag: Path, ros_context: Any, tmp_path) -> None:
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.nodes.power_monitor import PowerMonitorNode

    context, nodes = ros_context
    bag = load_bag(run_bag)
    params = bag.params()  # the run's parameters, as recorded: lockstep, 1 s at 1 kHz
    n = params.sim.steps
    assert (params.sim.mode, n) == ("lockstep", 1000)
    params_file = tmp_path / "run_params.yaml"
    params_file.write_text(bag.params_yaml or "", encoding="utf-8")
    monitor = PowerMonitorNode(
        context=context,
        parameter_overrides=flat_overrides(read_params_file(params_file)),  # type: ignore[arg-type]
    )
    nodes.append(monitor)
    collector = Collector(context, {POWER.name: Float64MultiArray}, _reader_qos())
    nodes.append(collector.node)
    # the graph's subscriptions are transient local; the offline bag's topics were recorded volatile
    player = _player(context, run_bag, topics=[STATE.name], rate=0.0, durability="transient_local")
    nodes.append(player)
    executor = make_executor(context)
    for node in nodes:
        executor.add_node(node)
    try:
        player.play(executor, lambda: False)
        assert player.done and player.exit_code == 0, player.error
        assert spin_until(executor, lambda: monitor.done and len(collector.blobs[POWER.name]) == n + 1, 20.0)
        assert player.flush(5.0) == []
    finally:
        executor.shutdown()
    assert player.counts == {STATE.name: n + 1}
    assert monitor.summary()["rejected"] == 0
    got = decode_rows(POWER, collector.blobs[POWER.name])
    want = bag.rows[POWER.name]
    assert got.shape == want.shape == (n + 1, POWER.size)
    np.testing.assert_array_equal(got[:, 1], np.arange(n + 1))
    deviation = np.abs(got - want)
    worst = np.unravel_index(int(np.argmax(deviation)), deviation.shape)
    print(f"max |replayed - recorded power| = {deviation.max():.3g} (field {POWER.fields[worst[1]]}, k {worst[0]})")
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9)
    assert np.abs(want[:, POWER.index("e_act")]).max() > 1.0  # the run consumed energy: not a trivial comparison


@pytest.mark.parametrize("ros_context", [101], indirect=True)
def test_rate_offset_filter_and_clock(run_bag: Path, ros_context: Any) -> None:
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    context, nodes = ros_context
    recorded = [(t, blob) for _topic, t, blob in iter_raw_messages(run_bag, [STATE.name]) if t >= 500_000_000]
    assert len(recorded) == 501  # k = 500..1000: the last 0.5 s of the run
    types = {STATE.name: Float64MultiArray, POWER.name: Float64MultiArray, CLOCK_TOPIC: Clock}
    collector = Collector(context, types, _reader_qos())
    nodes.append(collector.node)
    executor = make_executor(context)
    executor.add_node(collector.node)
    walls: dict[float, float] = {}
    loops: dict[float, float] = {}  # the playing loop's own wall time
    try:
        for rate in (0.25, 0.0):
            for blobs in (*collector.blobs.values(), *collector.times.values()):
                blobs.clear()
            player = _player(context, run_bag, topics=f"{STATE.name}", rate=rate, start_offset=0.5, clock=True)
            nodes.append(player)
            executor.add_node(player)
            start = time.monotonic()
            player.play(executor, lambda: False)
            walls[rate] = time.monotonic() - start
            loops[rate] = float(player.summary()["play_wall_s"])
            assert player.exit_code == 0, player.error
            assert spin_until(executor, lambda: len(collector.blobs[STATE.name]) == 501, 60.0)
            assert player.flush(5.0) == []
            executor.spin_once(timeout_sec=0.05)
            # the filter: only /halfcar/state (and the generated /clock), the offset: exactly k >= 500, bytes intact
            assert collector.blobs[STATE.name] == [blob for _t, blob in recorded], f"rate {rate}"
            assert collector.blobs[POWER.name] == []
            rows = decode_rows(STATE, collector.blobs[STATE.name])
            clock = [decode_clock(b) for b in collector.blobs[CLOCK_TOPIC]]
            np.testing.assert_allclose(clock, rows[:, 0], rtol=0.0, atol=1e-9)  # one /clock per row, at its t
            summary = player.summary()
            assert summary["messages_by_topic"] == {STATE.name: 501}
            if rate > 0.0:  # never early: the last row 0.5 s of bag, 2 s of wall, after the first
                received = np.asarray(collector.times[STATE.name])
                assert received[-1] - received[0] > 1.6, received[-1] - received[0]
                assert summary["play_wall_s"] >= 2.0 and summary["speed_factor"] <= 0.25 * (1 + 1e-9), summary
            executor.remove_node(player)
    finally:
        executor.shutdown()
    print(f"0.5 s of bag: rate 0.25 took {walls[0.25]:.3f} s, rate 0 {walls[0.0]:.3f} s")
    # rate 0.25 waits for each row's time (2 s), rate 0 for none; compared on the playing loop alone, not
    # on the whole play with its set-up (rate 1 beside two hogs on a throttled VM: 0.33 s against 0.63 s)
    assert loops[0.0] < loops[0.25] / 2, loops


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)})
    return env


def test_bad_parameters_exit_2_with_one_line(run_bag: Path, tmp_path: Path) -> None:
    cases = {
        "missing bag": ([f"bag:={tmp_path / 'nope'}"], "no such bag"),
        "no bag": (["rate:=1.0"], "'bag'"),
        "negative rate": ([f"bag:={run_bag}", "rate:=-1.0"], "'rate'"),
        "integer rate": ([f"bag:={run_bag}", "rate:=2"], "'rate'"),
        "unknown topic": ([f"bag:={run_bag}", "topics:=[/halfcar/stat]"], "/halfcar/state"),
        "offset past end": ([f"bag:={run_bag}", "start_offset:=5.0"], "'start_offset'"),
        "typo": ([f"bag:={run_bag}", "rat:=1.0"], "rat"),
    }
    procs = {}
    for name, (params, _) in cases.items():
        argv = [sys.executable, "-m", "halfcar_ros.nodes.bag_player", "--ros-args"]
        for p in params:
            argv += ["-p", p]
        procs[name] = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(102), cwd=ROOT
        )
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=300)  # seven processes importing rclpy at once
        lines = [line for line in (out + err).splitlines() if line.strip()]
        assert proc.returncode == 2, (name, out, err)
        assert len(lines) == 1, (name, lines)
        assert lines[0].startswith("bag_player: error: "), (name, lines)
        assert cases[name][1] in lines[0], (name, lines)
    print("\n".join(f"{name}: {proc.args[-1]}" for name, proc in procs.items()))


def test_executable_plays_across_processes(run_bag: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``bag_player`` as its own process (LOCALHOST discovery): waits for the subscriber, nothing is lost."""
    from std_msgs.msg import Float64MultiArray

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=103)
    collector = Collector(context, {STATE.name: Float64MultiArray}, _reader_qos())
    executor = make_executor(context)
    executor.add_node(collector.node)
    argv = [sys.executable, "-m", "halfcar_ros.nodes.bag_player", "--ros-args", "-p", f"bag:={run_bag}"]
    argv += [
        "-p",
        f"topics:=[{STATE.name}]",
        "-p",
        "rate:=0.0",
        "-p",
        "wait_for_subscribers:=1",
        "-p",
        "wait_timeout:=60.0",
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(103))
    try:
        assert spin_until(executor, lambda: proc.poll() is not None, 120.0)
        spin_until(executor, lambda: len(collector.blobs[STATE.name]) == 1001, 30.0)
        out = proc.communicate(timeout=30)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown()
        collector.node.destroy_node()
        rclpy.shutdown(context=context)
    print(out)
    assert proc.returncode == 0, out
    assert "summary: played 1001 messages" in out
    want = [blob for _topic, _t, blob in iter_raw_messages(run_bag, [STATE.name])]
    assert collector.blobs[STATE.name] == want


def test_recorded_qos_mapping() -> None:
    """Stored profiles -> rclpy: as offered; Fast DDS's unknown history / depth 0 -> KEEP_LAST fallback, said so."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from halfcar_ros.bag.metadata import Duration, QosProfile
    from halfcar_ros.nodes.playback_qos import FALLBACK_DEPTH, merge_profiles, to_rclpy_qos

    lockstep = QosProfile(depth=10000, durability="transient_local", lifespan=Duration(2, 500))
    got = to_rclpy_qos(lockstep)
    q = got.profile
    assert (q.history, q.depth, q.reliability, q.durability) == (
        HistoryPolicy.KEEP_LAST,
        10000,
        ReliabilityPolicy.RELIABLE,
        DurabilityPolicy.TRANSIENT_LOCAL,
    )
    assert q.lifespan.nanoseconds == 2_000_000_500 and got.note == ""
    fastdds = to_rclpy_qos(QosProfile(history="unknown", depth=0, reliability="best_effort"))
    assert (fastdds.profile.history, fastdds.profile.depth) == (HistoryPolicy.KEEP_LAST, FALLBACK_DEPTH)
    assert fastdds.profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert f"keep_last {FALLBACK_DEPTH}" in fastdds.note
    assert to_rclpy_qos(QosProfile(history="keep_all")).profile.history == HistoryPolicy.KEEP_ALL
    overridden = to_rclpy_qos(QosProfile(), reliability="best_effort", durability="transient_local", depth=7)
    assert (overridden.profile.reliability, overridden.profile.durability, overridden.profile.depth) == (
        ReliabilityPolicy.BEST_EFFORT,
        DurabilityPolicy.TRANSIENT_LOCAL,
        7,
    )
    # several publishers recorded: reliable / transient local only if all of them were
    mixed = merge_profiles([QosProfile(durability="transient_local"), QosProfile(reliability="best_effort")])
    assert mixed is not None and (mixed.reliability, mixed.durability) == ("best_effort", "volatile")
    assert to_rclpy_qos(QosProfile(depth=10), min_depth=500).profile.depth == 500  # rate 0: whole topic kept


@pytest.mark.parametrize("ros_context", [104], indirect=True)
def test_fallback_depth_in_startup_line_and_subscriber_timeout(tmp_path: Path, ros_context: Any) -> None:
    from halfcar_ros.bag.metadata import QosProfile
    from halfcar_ros.bag.writer import BagWriter
    from halfcar_ros.nodes.playback_qos import FALLBACK_DEPTH

    context, nodes = ros_context
    out = tmp_path / "fastdds"
    rows = np.zeros((3, STATE.size))
    rows[:, 1] = np.arange(3)
    with BagWriter(out) as bag:
        bag.add_topic(STATE.name, "std_msgs/msg/Float64MultiArray", qos=QosProfile(history="unknown", depth=0))
        for k, blob in enumerate(STATE.encode_many(rows)):
            bag.write(STATE.name, k * 1_000_000, blob)
    player = _player(context, out, wait_timeout=0.2)
    nodes.append(player)
    text = player.startup_text()
    assert f"{STATE.name} [reliable volatile keep_last {FALLBACK_DEPTH}]" in text
    assert f"recorded history unknown depth 0: keep_last {FALLBACK_DEPTH}" in text
    executor = make_executor(context)
    executor.add_node(player)
    try:
        player.play(executor, lambda: False)  # nobody subscribes: the wait times out, the run fails
    finally:
        executor.shutdown()
    assert player.exit_code == 1 and player.error is not None
    assert f"{STATE.name} has 0" in player.error
    assert player.counts == {STATE.name: 0}


def test_executables_player_into_power_monitor_process(run_bag: Path, tmp_path: Path, monkeypatch) -> None:
    """As a user runs it: ``bag_player`` and ``power_monitor`` as two processes, the power collected here."""
    from std_msgs.msg import Float64MultiArray

    bag = load_bag(run_bag)
    params_file = tmp_path / "run_params.yaml"
    params_file.write_text(bag.params_yaml or "", encoding="utf-8")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=105)
    collector = Collector(context, {POWER.name: Float64MultiArray}, _reader_qos())
    executor = make_executor(context)
    executor.add_node(collector.node)
    env = _env(105)
    monitor = subprocess.Popen(
        [sys.executable, "-m", "halfcar_ros.nodes.power_monitor", "--ros-args", "--params-file", str(params_file)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    # The monitor exits once its readers have acknowledged everything; make sure this test's collector
    # is one of them (discovered) before any state is played.
    assert spin_until(executor, lambda: collector.node.count_publishers(POWER.name) >= 1, 120.0), "no power publisher"
    argv = [sys.executable, "-m", "halfcar_ros.nodes.bag_player", "--ros-args", "-p", f"bag:={run_bag}"]
    for p in (f"topics:=[{STATE.name}]", "rate:=0.0", "wait_for_subscribers:=1", "durability:=transient_local"):
        argv += ["-p", p]
    player = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        done = spin_until(executor, lambda: player.poll() is not None and monitor.poll() is not None, 120.0)
        spin_until(executor, lambda: len(collector.blobs[POWER.name]) == bag.rows[POWER.name].shape[0], 30.0)
    finally:
        for proc in (player, monitor):
            if proc.poll() is None:
                proc.kill()
        executor.shutdown()
        collector.node.destroy_node()
        rclpy.shutdown(context=context)
    outputs = {"player": player.communicate()[0], "monitor": monitor.communicate()[0]}
    assert done, outputs
    assert (player.returncode, monitor.returncode) == (0, 0), outputs
    got = decode_rows(POWER, collector.blobs[POWER.name])
    want = bag.rows[POWER.name]
    assert got.shape == want.shape, outputs
    print(f"two processes: max |replayed - recorded power| = {np.abs(got - want).max():.3g}")
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-9)


def test_sigint_stops_a_looping_player_cleanly(run_bag: Path) -> None:
    argv = [sys.executable, "-m", "halfcar_ros.nodes.bag_player", "--ros-args", "-p", f"bag:={run_bag}"]
    argv += ["-p", "rate:=0.0", "-p", "loop:=true"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(106))
    assert proc.stdout is not None
    first = proc.stdout.readline()  # the start-up line: playing has begun
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out = first + proc.communicate(timeout=20)[0]
    assert proc.returncode == 0, out
    summary = [line for line in out.splitlines() if "summary:" in line]
    assert len(summary) == 1 and "stopped by signal" in summary[0], out
    assert "passes" in summary[0]
