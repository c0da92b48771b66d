"""The graph benchmark's baselines measure what they say (speed itself is the benchmark's job, not a test's)."""

from __future__ import annotations

import os

import pytest

from halfcar_ros.bench import ping_pong as bench_ping_pong

DOMAIN = 212


def test_two_process_ping_pong_reports_round_trips() -> None:
    result = bench_ping_pong.ping_pong("events", True, DOMAIN, pings=50)
    assert 0.0 < result["median_us"] <= result["p99_us"]
    assert result["mean_us"] > 0.0 and result["cpu_us_per_round_trip"] > 0.0
    assert result["sched_policy"] == result["ponger_sched_policy"] == os.SCHED_OTHER


def test_sched_fifo_ping_pong_runs_both_processes_under_sched_fifo_or_says_it_cannot() -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        permitted = False
    else:
        permitted = True
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    result = bench_ping_pong.ping_pong_fifo(50, DOMAIN + 1, pings=50)
    if not permitted:
        assert result is None
        pytest.skip("SCHED_FIFO is not permitted here")
    assert result is not None
    assert 0.0 < result["median_us"] <= result["p99_us"]
    assert result["sched_policy"] == result["ponger_sched_policy"] == os.SCHED_FIFO


def test_unanswered_warm_up_pings_are_sent_again_and_answers_are_matched_by_index() -> None:
    """A ponger that drops its first pings (as a writer not yet matched to the pinger's reader does), then
    echoes each ping twice: the warm-up resends, and every measured round trip is its own ping's."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    qos = bench_ping_pong._qos()
    ping_topic, pong_topic = bench_ping_pong.PING_TOPIC, bench_ping_pong.PONG_TOPIC
    context = bench_ping_pong._init(DOMAIN + 2, "OFF")
    try:
        executor = bench_ping_pong._executor("events", context)
        ponger = rclpy.create_node("dropping_pong", context=context)
        echo = ponger.create_publisher(Float64MultiArray, pong_topic, qos)
        seen: list[bytes] = []

        def on_ping(blob: bytes) -> None:
            seen.append(blob)
            if len(seen) > 3:
                echo.publish(blob)
                echo.publish(blob)

        ponger.create_subscription(Float64MultiArray, ping_topic, on_ping, qos, raw=True)
        pinger = rclpy.create_node("pinger", context=context)
        got: list[bytes] = []
        pub = pinger.create_publisher(Float64MultiArray, ping_topic, qos)
        sub = pinger.create_subscription(Float64MultiArray, pong_topic, got.append, qos, raw=True)
        executor.add_node(ponger)
        executor.add_node(pinger)
        bench_ping_pong._wait_for_ponger(executor, pub, sub)
        rtts, _cpu = bench_ping_pong._round_trips(executor, pub, got, 20, None)
        assert len(rtts) == 20 and min(rtts) > 0.0
        assert len(seen) == bench_ping_pong.WARMUP + 20 + 3  # ping 0 sent three more times
        executor.shutdown()
    finally:
        rclpy.shutdown(context=context)
