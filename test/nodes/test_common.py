"""Shared node code without a running graph: argument parsing, rcl's parameter precedence, descriptors."""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.core.params import SCHEMA, SPECS, ParamError
from halfcar_ros.nodes.codec import MessageRejectedError, codec, encode_row, encode_values
from halfcar_ros.nodes.parameters import descriptor_for
from halfcar_ros.nodes.ros_args import RosArgs, format_override, parse_ros_args, parse_value, prevalidate
from halfcar_ros.nodes.teardown import FAULTHANDLER_TIMEOUT_LINE
from halfcar_ros.topics import COMMAND, STATE, TopicLayout

CONFIG = str(Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml")


def test_parse_ros_args_finds_files_and_overrides() -> None:
    args = parse_ros_args(
        [
            "exe",
            "--ros-args",
            "--params-file",
            "a.yaml",
            "-p",
            "sim.duration:=2.0",
            "-p",
            "controller:algorithm:=passive",
        ]
    )
    assert args.params_files == ["a.yaml"]
    assert args.overrides == {"sim.duration": 2.0}
    assert args.node_overrides == {"controller": {"algorithm": "passive"}}


@pytest.mark.parametrize(
    ("text", "value"), [("3", 3), ("3.0", 3.0), ("1e-07", 1e-07), ("true", True), ("sine", "sine"), ("", "")]
)
def test_values_are_typed_as_rcl_types_them(text: str, value: object) -> None:
    parsed = parse_value(text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize("value", [2.0, 1e-07, 3, True, "composite", 1e6])
def test_format_override_round_trips(value: object) -> None:
    parsed = parse_value(format_override(value))
    assert parsed == value and type(parsed) is type(value)


def test_node_section_wins_over_plain_p_and_node_p_wins_over_the_file(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(
        Path(CONFIG).read_text() + "controller:\n  ros__parameters:\n    controller:\n      algorithm: passive\n"
    )
    plain = RosArgs([str(path)], {"controller.algorithm": "conventional"})
    assert prevalidate("controller", plain)[0].controller.algorithm == "passive"  # as rclpy does
    assert prevalidate("plant_simulator", plain)[0].controller.algorithm == "conventional"
    own = RosArgs([str(path)], {}, {"controller": {"controller.algorithm": "conventional"}})
    assert prevalidate("controller", own)[0].controller.algorithm == "conventional"


def test_algorithm_alias_and_node_local_parameters() -> None:
    params, local = prevalidate("controller", RosArgs([CONFIG], {}, {"controller": {"algorithm": "passive"}}))
    assert params.controller.algorithm == "passive" and local["algorithm"] == "passive"
    with pytest.raises(ParamError, match="unknown parameter"):
        prevalidate("road_profile", RosArgs([CONFIG], {"algorithm": "passive"}))


def test_descriptors_carry_units_ranges_and_read_only() -> None:
    mass = descriptor_for(SPECS["vehicle.M"])
    assert "[kg]" in mass.description and mass.read_only
    assert mass.floating_point_range[0].from_value == 0.0
    substeps = descriptor_for(SPECS["sim.substeps"])
    assert (substeps.integer_range[0].from_value, substeps.integer_range[0].to_value) == (1, 1000)
    road = descriptor_for(SPECS["road.type"])
    assert "sine" in road.additional_constraints
    assert all(descriptor_for(spec).description for spec in SCHEMA)


DECODERS = {
    "decode": lambda layout, blob: codec(layout).decode(blob).tolist(),
    "decode_values": lambda layout, blob: list(codec(layout).decode_values(blob)),
}


def _with_garbage_padding(layout: TopicLayout, blob: bytes) -> bytes:
    """``blob`` with every alignment-padding byte of the prefix set to garbage (serializers need not zero them)."""
    arr = np.frombuffer(blob, dtype=np.uint8).copy()
    pad = np.flatnonzero(~layout.cdr_prefix_mask)
    arr[pad[pad != 0]] = 0xA5  # byte 0 is the encapsulation kind
    return arr.tobytes()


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


def _rclpy_message(label: str, data: list[float]) -> bytes:
    """A Float64MultiArray serialized by rclpy (garbage in its padding, as rclpy leaves it)."""
    serialization = pytest.importorskip("rclpy.serialization")
    std_msgs = pytest.importorskip("std_msgs.msg")
    msg = std_msgs.Float64MultiArray()
    msg.layout.dim = [std_msgs.MultiArrayDimension(label=label, size=len(data), stride=len(data))]
    msg.data = data
    return bytes(serialization.serialize_message(msg))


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


def test_fast_logger_writes_through_rcutils_and_honours_the_level() -> None:
    """``fast_logger`` (rcutils directly, not rclpy's frame-inspecting logger) prints like the node's logger."""
    import os
    import subprocess
    import sys

    pytest.importorskip("rclpy")
    script = (
        "import os, rclpy\n"
        "from rclpy.logging import LoggingSeverity\n"
        "from halfcar_ros.nodes.fast_log import fast_logger\n"
        "ctx = rclpy.Context(); rclpy.init(context=ctx, domain_id=115)\n"
        "node = rclpy.create_node('fastlog_test', context=ctx)\n"
        "emit = fast_logger(node.get_logger())\n"
        "emit('info', 'first line')\n"
        "node.get_logger().set_level(LoggingSeverity.WARN)\n"
        "emit('info', 'below the level')\n"
        "emit('warning', 'a warning')\n"
        "emit('error', 'an error')\n"
        "node.destroy_node(); rclpy.shutdown(context=ctx)\n"
    )
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "RCUTILS_COLORIZED_OUTPUT": "0"}
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = [ln for ln in (result.stdout + result.stderr).splitlines() if "[fastlog_test]" in ln]
    assert [(ln.split("]")[0], ln.split(": ", 1)[1]) for ln in lines] == [
        ("[INFO", "first line"),
        ("[WARN", "a warning"),
        ("[ERROR", "an error"),
    ], lines


def _run_script(script: str) -> tuple[subprocess.CompletedProcess[str], float]:
    """Run ``script`` in a fresh interpreter at the repository root; the result and its wall time [s]."""
    root = Path(__file__).resolve().parents[2]
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=root, env=dict(os.environ)
    )
    return result, time.monotonic() - started


@pytest.mark.parametrize("cancelled", [False, True])
def test_teardown_watchdog_ends_a_hung_teardown_with_the_runs_code(cancelled: bool) -> None:
    """A teardown that hangs past the timeout ends the process with the run's exit code and one line;
    a cancelled watchdog (the teardown finished) does nothing, its backstop included."""
    script = (
        "import time\n"
        "from halfcar_ros.nodes.teardown import TeardownWatchdog\n"
        "watchdog = TeardownWatchdog(0.3, lambda: 3, 'probe', backstop_s=0.3)\n"
        + ("watchdog.cancel()\ntime.sleep(1.2)\nprint('finished')\n" if cancelled else "time.sleep(30)\n")
    )
    result, wall = _run_script(script)
    if cancelled:
        assert (result.returncode, result.stdout.strip(), result.stderr) == (0, "finished", ""), result.stderr
    else:
        assert result.returncode == 3, result.stderr
        assert wall < 20
        assert result.stderr.strip().splitlines() == ["probe: teardown did not finish within 0.3 s; exiting (code 3)"]


def test_teardown_watchdog_backstop_ends_a_hang_that_holds_the_gil() -> None:
    """A C call that hangs holding the GIL (here: libc sleep through ctypes.PyDLL) stops the Python
    watchdog thread too; faulthandler's backstop still ends the process (code 1) with the stack."""
    from halfcar_ros.graph.processes import hung_in_teardown

    script = (
        "import ctypes\n"
        "from halfcar_ros.nodes.teardown import TeardownWatchdog\n"
        "print('[INFO] [0.0] [probe]: summary: steps 1', flush=True)\n"
        "watchdog = TeardownWatchdog(0.3, lambda: 0, 'probe', backstop_s=0.5)\n"
        "ctypes.PyDLL(None).sleep(30)  # holds the GIL for 30 s\n"
    )
    result, wall = _run_script(script)
    assert result.returncode == 1, result.stderr
    assert wall < 20
    assert result.stderr.startswith("Timeout (0:00:00.8"), result.stderr  # faulthandler: 0.3 + 0.5 s
    assert FAULTHANDLER_TIMEOUT_LINE.match(result.stderr.splitlines()[0])
    assert 'File "<string>", line 5 in <module>' in result.stderr  # where it hung
    assert "teardown did not finish" not in result.stderr  # the Python thread never got the GIL
    assert hung_in_teardown(result.stdout + result.stderr)


def test_drop_realtime_priority_puts_every_thread_back_to_normal_scheduling() -> None:
    """The threads created under SCHED_FIFO (as the DDS threads are) all return to SCHED_OTHER."""
    script = (
        "import os, threading\n"
        "from halfcar_ros.nodes.scheduling import drop_realtime_priority\n"
        "try:\n"
        "    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))\n"
        "except OSError:\n"
        "    print('not permitted'); raise SystemExit(0)\n"
        "gate = threading.Event()\n"
        "workers = [threading.Thread(target=gate.wait) for _ in range(3)]\n"
        "for w in workers: w.start()\n"
        "tids = [int(t) for t in os.listdir('/proc/self/task')]\n"
        "before = sum(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)\n"
        "changed = drop_realtime_priority()\n"
        "after = sum(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)\n"
        "gate.set()\n"
        "print(before, changed, after)\n"
    )
    result, _wall = _run_script(script)
    assert result.returncode == 0, result.stderr
    if result.stdout.strip() == "not permitted":
        pytest.skip("SCHED_FIFO is not permitted here")
    assert result.stdout.split() == ["4", "4", "0"], result.stdout


def test_loop_stats_groups_consecutive_misses_into_episodes_and_keeps_the_first(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from halfcar_ros.nodes import rate_loop

    monkeypatch.setattr(rate_loop, "MISS_EPISODES_KEPT", 2)
    stats = rate_loop.LoopStats(capacity=100)
    for i in range(20):
        stats.add(10.0 + 0.001 * i, 0.0)
    # ticks 3, 4, 5 (one episode), 9 (another), 12-13 (a third: counted, not kept)
    for tick, late in ((3, 0.0002), (4, 0.0009), (5, 0.0004), (9, 0.0), (12, 0.0), (13, 0.0)):
        due = 10.0 + 0.001 * tick
        stats.add_miss(tick, due, due + 0.0015, late)
    assert stats.deadline_misses == 6
    assert stats.miss_episode_count == 3
    windows = stats.miss_windows()
    assert [(w["tick"], w["misses"]) for w in windows] == [(3, 3), (9, 1)]
    first = windows[0]
    assert first["perf_from"] == pytest.approx(10.003) and first["perf_to"] == pytest.approx(10.0065)
    assert first["at_s"] == pytest.approx(0.003) and first["duration_ms"] == pytest.approx(3.5)
    assert first["late_max_ms"] == pytest.approx(0.9)
    report = stats.report(0.001)
    assert report["deadline_miss_episodes"] == 3 and report["deadline_miss_windows"] == windows


def test_rate_loop_runs_late_ticks_back_to_back_and_reports_them_as_one_episode() -> None:
    """A tick that takes 30 ms at 200 Hz: it and the five ticks due during it miss, in one episode."""
    import rclpy

    from halfcar_ros.nodes.rate_loop import RateLoop
    from halfcar_ros.nodes.runner import make_executor

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=86)
    executor = make_executor(context)
    loop = RateLoop(200.0)
    ticks: list[float] = []

    def tick() -> bool:
        ticks.append(time.perf_counter())
        if len(ticks) == 6:  # tick 5
            time.sleep(0.030)
        return True

    try:
        loop.run(executor, tick, lambda: len(ticks) >= 30)
    finally:
        executor.shutdown()
        rclpy.shutdown(context=context)
    assert len(ticks) == 30
    windows = loop.stats.miss_windows()
    stalled = next(w for w in windows if w["tick"] == 5)
    assert 6 <= stalled["misses"] <= 7  # ticks 5..10 (11 only if the machine stalled as well)
    assert stalled["duration_ms"] >= 30.0
    assert stalled["at_s"] == pytest.approx(0.025, abs=0.002)
    # no tick skipped: 6..10 ran right after the slow one, then the schedule went on
    assert ticks[10] - ticks[5] == pytest.approx(0.030, abs=0.005)
    assert loop.stats.deadline_misses >= 6
