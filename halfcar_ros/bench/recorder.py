"""Benchmark of the recorder (a script, not a test): the message rate it sustains with no message lost.

    python -m halfcar_ros.bench.recorder [--quick] [--json out.json]

(after ``colcon build`` and ``source install/setup.bash``; ``make bench`` calls :func:`run_benchmark`).

* **Live**: the real ``recorder`` executable (``<prefix>/lib/halfcar_ros/recorder``, started as
  ``run_graph`` starts it: ``--ros-args --params-file config/halfcar.yaml -p recorder:...``,
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, ``ROS_DOMAIN_ID`` :data:`DOMAIN_ID`) records
  ``/halfcar/state`` with the realtime QoS of the graph (reliable, transient local, keep last
  :data:`~halfcar_ros.nodes.qos.REALTIME_DEPTH`; a reliable keep-last reader drops its oldest
  unread samples when it falls that far behind, so a recorder that cannot keep up *loses*
  messages rather than slowing the graph).  This process publishes STATE-sized raw
  ``Float64MultiArray`` messages (the bytes the plant sends, step index ``k`` numbering every
  message of the run) at increasing rates (:data:`RATES`, :data:`LEVEL_S` seconds each, paced on
  ``perf_counter`` in 1 ms bursts), waiting for the acknowledgements and a short pause between
  levels.  At the end the recorder is stopped with SIGINT (it drains and closes the bag) and the
  bag is read back with :func:`halfcar_ros.bag.reader.load_bag`: a level is *lossless* when every
  one of its ``k`` is in the bag exactly once (the loss is known only from the bag, so every
  level runs; they stop early only when this process cannot publish half the target rate).
  Reported per level: the target and the achieved publish rate, messages published / recorded /
  lost, and the recorder's receive rate (from the bag's receive time stamps).  The headline is
  the highest achieved publish rate with zero loss.
* **Baseline** (same run): :class:`~halfcar_ros.bag.writer.BagWriter` alone writing the same
  messages in a tight loop (messages/s, best of 3), the recorder's ceiling without rclpy.
* **Demand**: what the graph asks of the recorder, 6 messages per step (``/clock`` and the five
  ``/halfcar/*`` topics): 6 000 msgs/s in realtime at 1 kHz; in lockstep 6 / step time.

Bounded in time: about 40 s full, 15 s quick (start-up of the recorder included).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.nodes.context import ros_context

#: ROS_DOMAIN_ID of the benchmark (the performance engineer's range is 60..69).
DOMAIN_ID = 68
#: Target publish rates [msgs/s], full and quick.
RATES = (1000, 5000, 10000, 15000, 20000, 50000)
QUICK_RATES = (1000, 5000, 10000, 20000)
#: Seconds per level, full and quick.
LEVEL_S = 3.0
QUICK_LEVEL_S = 1.0
#: Pause after each level (acknowledgements, then the recorder's queue) [s].
SETTLE_S = 0.5
TOPIC = "/halfcar/state"
#: Messages per step that the graph publishes and the recorder records (/clock + 5 topics).
MESSAGES_PER_STEP = 6


def _params_file() -> str:
    from halfcar_ros.bench.graph import _params_file as graph_params

    return graph_params()


def _blob_factory() -> tuple[bytes, bytes]:
    """The STATE message as (CDR prefix, values after t and k): message k is prefix + (t, k) + tail."""
    from halfcar_ros.topics import STATE

    row = np.linspace(0.1, 1.0, STATE.size)
    return STATE.cdr_prefix, row[2:].tobytes()


def offline_writer_rate(n: int, workdir: Path, repeat: int = 3) -> dict[str, float]:
    """BagWriter alone: ``n`` STATE messages written in a loop; messages/s, best of ``repeat``."""
    from halfcar_ros.bag.writer import BagWriter
    from halfcar_ros.topics import FLOAT64_MULTI_ARRAY

    prefix, tail = _blob_factory()
    pack = struct.Struct("<dd").pack
    blobs = [prefix + pack(k * 1e-3, float(k)) + tail for k in range(n)]
    best = float("inf")
    for i in range(repeat):
        path = workdir / f"offline_{i}"
        started = time.perf_counter()
        with BagWriter(path) as bag:
            bag.add_topic(TOPIC, FLOAT64_MULTI_ARRAY)
            write = bag.write
            stamp = time.time_ns()
            for k, blob in enumerate(blobs):
                write(TOPIC, stamp + k, blob)
        best = min(best, time.perf_counter() - started)
        shutil.rmtree(path, ignore_errors=True)
    return {"messages": float(n), "best_s": best, "msgs_per_s": n / best}


def _start_recorder(bag: Path, log: Path, domain: int) -> subprocess.Popen[bytes]:
    from halfcar_ros.graph.processes import executable

    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_COLORIZED_OUTPUT": "0",
    }
    env.pop("HALFCAR_SUMMARY_DIR", None)
    command = [
        str(executable("recorder")), "--ros-args", "--params-file", _params_file(),
        "-p", "recorder:sim.mode:=realtime", "-p", f"recorder:topics:={TOPIC}", "-p", f"recorder:output:={bag}",
    ]  # fmt: skip
    with log.open("wb") as out:
        return subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 20.0) -> int | None:
    for sig, grace in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=grace)
    return proc.poll()


def _publish_level(pub: Any, first_k: int, rate: float, seconds: float) -> tuple[int, float]:
    """Publish ``rate * seconds`` messages numbered from ``first_k``, paced in 1 ms bursts; (count, wall s)."""
    prefix, tail = _blob_factory()
    pack = struct.Struct("<dd").pack
    publish = pub.publish
    n = int(rate * seconds)
    perf = time.perf_counter
    started = perf()
    sent = 0
    while sent < n:
        due = min(n, int((perf() - started) * rate) + 1)
        while sent < due:
            k = first_k + sent
            publish(prefix + pack(k * 1e-3, float(k)) + tail)
            sent += 1
        ahead = sent / rate - (perf() - started)
        if ahead > 0.0:
            time.sleep(min(ahead, 0.001))
    return sent, perf() - started


def live_levels(rates: tuple[int, ...], level_s: float, workdir: Path, domain: int) -> dict[str, Any]:
    """Publish each level to the real recorder, stop it, and count what the bag holds."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.nodes.qos import qos_for

    bag_dir = workdir / "live"
    log = workdir / "recorder.log"
    proc = _start_recorder(bag_dir, log, domain)
    context = ros_context(domain)
    node = rclpy.create_node("bench_recorder_publisher", context=context)
    levels: list[dict[str, Any]] = []
    try:
        pub = node.create_publisher(Float64MultiArray, TOPIC, qos_for("realtime"))
        _wait_for_recorder(pub, proc, log)
        levels = _publish_levels(pub, rates, level_s)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        code = _stop(proc)
    if code not in (0, None):
        raise RuntimeError(f"recorder exited with code {code}: {log.read_text()[-500:]}")
    return _count_recorded(bag_dir, levels)


def _wait_for_recorder(pub: Any, proc: subprocess.Popen[bytes], log: Path) -> None:
    """Until the recorder subscribes (RuntimeError if it exits or takes over 30 s), then its side of the match."""
    deadline = time.monotonic() + 30.0
    while pub.get_subscription_count() < 1:
        if proc.poll() is not None:
            raise RuntimeError(f"recorder exited with code {proc.returncode}: {log.read_text()[-500:]}")
        if time.monotonic() > deadline:
            raise RuntimeError("recorder did not subscribe within 30 s")
        time.sleep(0.05)
    time.sleep(0.5)  # the recorder's side of the match


def _publish_levels(pub: Any, rates: tuple[int, ...], level_s: float) -> list[dict[str, Any]]:
    """Publish each rate for ``level_s``, consecutive step indices across levels; what each level sent."""
    from rclpy.duration import Duration

    levels: list[dict[str, Any]] = []
    k = 0
    for rate in rates:
        sent, wall = _publish_level(pub, k, float(rate), level_s)
        acked = bool(pub.wait_for_all_acked(Duration(seconds=10)))
        time.sleep(SETTLE_S)
        levels.append({"target_msgs_per_s": float(rate), "first_k": k, "published": sent,
                       "achieved_msgs_per_s": sent / wall, "acked": acked})  # fmt: skip
        k += sent
        if rate >= 10000 and sent / wall < 0.5 * rate:
            break  # this process cannot publish faster; higher targets would say nothing new
    time.sleep(SETTLE_S)
    return levels


def _count_recorded(bag_dir: Path, levels: list[dict[str, Any]]) -> dict[str, Any]:
    """Per level, what the bag holds of it (recorded, lost, duplicated, the receive rate); the best lossless rate."""
    from halfcar_ros.bag.reader import load_bag

    bag = load_bag(bag_dir, topics=[TOPIC])
    ks = bag.rows[TOPIC][:, 1].astype(np.int64) if TOPIC in bag.rows else np.zeros(0, dtype=np.int64)
    stamps = bag.timestamps.get(TOPIC, np.zeros(0, dtype=np.int64))
    best = 0.0
    for level in levels:
        lo, hi = level["first_k"], level["first_k"] + level["published"]
        inside = (ks >= lo) & (ks < hi)
        got = ks[inside]
        unique = int(np.unique(got).size)
        level["recorded"] = int(got.size)
        level["lost"] = level["published"] - unique
        level["duplicates"] = int(got.size) - unique
        t = np.sort(stamps[inside])
        level["recorder_receive_msgs_per_s"] = float((t.size - 1) / ((t[-1] - t[0]) * 1e-9)) if t.size > 1 else 0.0
        level["lossless"] = level["lost"] == 0 and level["duplicates"] == 0
        if level["lossless"]:
            best = max(best, float(level["achieved_msgs_per_s"]))
    return {
        "levels": levels,
        "max_lossless_msgs_per_s": best,
        "all_lossless": all(level["lossless"] for level in levels),
        "recorder_qos": _qos_text(),
        "bag_messages": int(ks.size),
    }


def _qos_text() -> str:
    """The recorder's realtime QoS, from the one definition (``topics.GRAPH_QOS``)."""
    from halfcar_ros.topics import GRAPH_QOS

    q = GRAPH_QOS["realtime"]
    return f"{q.reliability}, {q.durability}, {q.history} {q.depth} (realtime)"


def run_benchmark(quick: bool = False, domain: int = DOMAIN_ID) -> dict[str, Any]:
    """Every figure of the module docstring (the entry point of ``make bench``)."""
    started = time.monotonic()
    rates = QUICK_RATES if quick else RATES
    level_s = QUICK_LEVEL_S if quick else LEVEL_S
    workdir = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    try:
        offline = offline_writer_rate(20000 if quick else 100000, workdir)
        live = live_levels(rates, level_s, workdir, domain)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    best = live["max_lossless_msgs_per_s"]
    return {
        "live": live,
        "offline_bag_writer": offline,
        "max_lossless_over_offline_writer": best / offline["msgs_per_s"],
        "graph_demand_realtime_1khz_msgs_per_s": MESSAGES_PER_STEP * 1000.0,
        "max_lossless_over_realtime_demand": best / (MESSAGES_PER_STEP * 1000.0),
        "level_s": level_s,
        "wall_s": time.monotonic() - started,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_recorder", description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="four 1 s levels")
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument("--domain-id", type=int, default=DOMAIN_ID)
    args = parser.parse_args(argv)
    results = run_benchmark(args.quick, args.domain_id)
    text = json.dumps(results, indent=1)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
