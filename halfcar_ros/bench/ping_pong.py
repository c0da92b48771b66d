"""The baselines of the graph's figures: the bare rclpy round trip of one message between two nodes.

A serialized ``Float64MultiArray`` of the state's size (26 doubles, RELIABLE, raw bytes as the
nodes send them) is sent and echoed back, :data:`PINGS` times after a warm-up, between two
processes or within one, with ``SingleThreadedExecutor`` or ``EventsExecutor``: the round trip's
median and p99, and the CPU both ends spent per round trip.  A lockstep step is one such round
trip (state out, command back) plus the nodes' work, which makes it the graph's floor.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.nodes.middleware import use_halfcar_dds_profile

PINGS = 2000
WARMUP = 200
#: warm-up: an unanswered ping is sent again after this [s], for at most WARMUP_S in all.
PING_RESEND_S = 0.5
WARMUP_S = 30.0
PING_TOPIC = "/bench/ping"
PONG_TOPIC = "/bench/pong"
_ROOT = Path(__file__).resolve().parent
_TICKS = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    """CPU seconds (user + system) another process has used so far, from ``/proc/<pid>/stat``."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICKS


def _init(domain: int, discovery: str) -> Any:
    import rclpy
    from rclpy.context import Context

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    use_halfcar_dds_profile()  # the baselines run on the same DDS profile as the graph
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    return context


def _executor(kind: str, context: Any) -> Any:
    from rclpy.executors import SingleThreadedExecutor

    from halfcar_ros.nodes.runner import make_executor

    return make_executor(context) if kind == "events" else SingleThreadedExecutor(context=context)


def _qos() -> Any:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _make_ponger(context: Any) -> Any:
    import rclpy
    from std_msgs.msg import Float64MultiArray

    node = rclpy.create_node("bench_pong", context=context)
    pub = node.create_publisher(Float64MultiArray, PONG_TOPIC, _qos())
    node.create_subscription(Float64MultiArray, PING_TOPIC, pub.publish, _qos(), raw=True)
    return node


def pong_main(kind: str, domain: int, seconds: float, discovery: str = "LOCALHOST") -> int:
    """The ponger process: echo every ping until killed or ``seconds`` pass."""
    context = _init(domain, discovery)
    node = _make_ponger(context)
    executor = _executor(kind, context)
    executor.add_node(node)
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    executor.shutdown()
    node.destroy_node()
    import rclpy

    rclpy.shutdown(context=context)
    return 0


def ping_pong(
    kind: str,
    two_processes: bool,
    domain: int,
    pings: int = PINGS,
    before_teardown: Callable[[], Any] | None = None,
    discovery: str = "LOCALHOST",
    launch_ponger: Callable[[list[str], dict[str, str]], subprocess.Popen[bytes]] | None = None,
) -> dict[str, float]:
    """Round-trip times [us] of ``pings`` sequential ping-pongs (median, p99, mean), and the
    scheduling policy (``os.SCHED_*``) of this process and of the ponger's.

    ``before_teardown`` is called once the pings are done, before the ponger is stopped.
    ``discovery`` is both processes' ROS_AUTOMATIC_DISCOVERY_RANGE; ``launch_ponger(command, env)``
    starts the ponger process (default: here, with ``env``; the two-host ping-pong starts it in
    the other network namespace: :mod:`halfcar_ros.bench.two_hosts`).
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray

    proc = None
    context = _init(domain, discovery if two_processes else "OFF")
    node = rclpy.create_node("bench_ping", context=context)
    executor = _executor(kind, context)
    pong_node = None
    if two_processes:
        env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery}
        command = [sys.executable, "-m", "halfcar_ros.bench.ping_pong", "pong", kind, str(domain), "600",
                   discovery]  # fmt: skip
        proc = (launch_ponger or _launch_here)(command, env)
    else:
        pong_node = _make_ponger(context)
        executor.add_node(pong_node)
    got: list[bytes] = []
    pub = node.create_publisher(Float64MultiArray, PING_TOPIC, _qos())
    sub = node.create_subscription(Float64MultiArray, PONG_TOPIC, got.append, _qos(), raw=True)
    executor.add_node(node)
    try:
        _wait_for_ponger(executor, pub, sub)
        rtts, cpu = _round_trips(executor, pub, got, pings, proc)
        return _result(rtts, cpu, pings, proc)
    finally:
        if before_teardown is not None:
            before_teardown()
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)
        executor.shutdown()
        node.destroy_node()
        if pong_node is not None:
            pong_node.destroy_node()
        rclpy.shutdown(context=context)


def _wait_for_ponger(executor: Any, pub: Any, sub: Any) -> None:
    """Spin until the ponger's reader and writer are matched (at most 60 s; RuntimeError if it never appears)."""
    deadline = time.monotonic() + 60
    while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    if pub.get_subscription_count() < 1:
        raise RuntimeError("ping-pong: the ponger did not appear")


def _round_trips(
    executor: Any, pub: Any, got: list[bytes], pings: int, proc: subprocess.Popen[bytes] | None
) -> tuple[list[float], float]:
    """``WARMUP`` then ``pings`` sequential ping-pongs: the measured round trips [s] and the CPU of both ends [s].

    A ping counts as answered by the pong that echoes its index.  The ends see each other before
    every endpoint has matched (discovery is per endpoint and per side): the ponger's volatile
    writer can send the first pongs to a reader it has not matched yet, which never gets them.
    So an unanswered warm-up ping is sent again (for up to :data:`WARMUP_S`); a measured one fails.
    """
    from halfcar_ros.nodes.codec import codec
    from halfcar_ros.topics import STATE

    index_of = codec(STATE).decode_values
    row = np.zeros(STATE.size)
    rtts: list[float] = []
    cpu_from = pong_from = 0.0
    warmup_end = time.monotonic() + WARMUP_S
    for i in range(WARMUP + pings):
        if i == WARMUP:
            cpu_from = time.process_time()
            pong_from = process_cpu_s(proc.pid) if proc is not None else 0.0
        row[1] = float(i)
        blob = STATE.encode(row)
        got.clear()
        t0 = time.perf_counter()
        pub.publish(blob)
        limit = t0 + (PING_RESEND_S if i < WARMUP else 2.0)
        while True:
            while not got and time.perf_counter() < limit:
                executor.spin_once(timeout_sec=0.5)
            t1 = time.perf_counter()
            if any(index_of(answer)[1] == i for answer in got):
                break
            got.clear()  # the late echoes of earlier pings
            if t1 < limit:
                continue
            if i >= WARMUP or time.monotonic() > warmup_end:
                raise RuntimeError(f"ping-pong: no answer to ping {i}")
            pub.publish(blob)
            limit = time.perf_counter() + PING_RESEND_S
        if i >= WARMUP:
            rtts.append(t1 - t0)
    cpu = time.process_time() - cpu_from  # this process (in one process: both ends)
    if proc is not None:
        cpu += process_cpu_s(proc.pid) - pong_from
    return rtts, cpu


def _result(rtts: list[float], cpu: float, pings: int, proc: subprocess.Popen[bytes] | None) -> dict[str, float]:
    """The round trips' median, p99 and mean [us], the CPU per round trip and the scheduling policies."""
    us = np.asarray(rtts) * 1e6
    result = {
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(us.mean()),
        # CPU of both ends per round trip (the ponger's at /proc's 10 ms resolution)
        "cpu_us_per_round_trip": 1e6 * cpu / pings,
        "sched_policy": float(os.sched_getscheduler(0)),
    }
    if proc is not None:
        result["ponger_sched_policy"] = float(os.sched_getscheduler(proc.pid))
    return result


def _launch_here(command: list[str], env: dict[str, str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen(command, env=env, cwd=str(_ROOT.parent.parent))


def ping_pong_fifo_main(priority: int, domain: int, pings: int) -> int:
    """``python -m halfcar_ros.bench.ping_pong ping-fifo P DOMAIN PINGS``: a two-process EventsExecutor
    ping-pong with both processes under SCHED_FIFO ``P`` (the ponger inherits it); prints the result
    as JSON, exit 3 if SCHED_FIFO is not permitted."""
    from halfcar_ros.nodes.scheduling import drop_realtime_priority

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        print(f"ping_pong: SCHED_FIFO {priority} not permitted: {exc}", file=sys.stderr)
        return 3
    result = ping_pong("events", True, domain, pings, before_teardown=drop_realtime_priority)
    print(json.dumps(result))
    return 0


def ping_pong_fifo(priority: int, domain: int, pings: int) -> dict[str, float] | None:
    """:func:`ping_pong_fifo_main` in a fresh process; None where SCHED_FIFO is not permitted."""
    result = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.bench.ping_pong", "ping-fifo", str(priority), str(domain), str(pings)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=str(_ROOT.parent.parent),
    )
    if result.returncode == 3:
        return None
    if result.returncode != 0:
        raise RuntimeError(f"ping-pong under SCHED_FIFO failed: {result.stderr.strip()[-2000:]}")
    out: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return out


def main(argv: list[str] | None = None) -> int:
    """The processes the ping-pongs start: ``pong KIND DOMAIN [SECONDS [DISCOVERY]]``, ``ping-fifo P DOMAIN PINGS``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["ping-fifo"] and len(args) == 4:
        return ping_pong_fifo_main(int(args[1]), int(args[2]), int(args[3]))
    if args[:1] == ["pong"] and len(args) >= 3:
        seconds = float(args[3]) if len(args) > 3 else 600.0
        return pong_main(args[1], int(args[2]), seconds, *args[4:5])
    usage = "pong KIND DOMAIN [SECONDS [DISCOVERY]] | ping-fifo P DOMAIN PINGS"
    print(f"usage: python -m halfcar_ros.bench.ping_pong {usage}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
