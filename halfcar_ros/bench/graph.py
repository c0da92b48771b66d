"""Benchmark of the node graph (a script, not a test): ping-pong, lockstep step time, realtime timing.

    python -m halfcar_ros.bench.graph [--out DIR] [--realtime-seconds 30] [--quick]

(after ``colcon build`` and ``source install/setup.bash``; ``make bench`` calls :func:`run_benchmark`).
Side by side, in one run:

* **ping-pong**: the bare rclpy round trip of a serialized ``Float64MultiArray`` of the state's
  size (26 doubles, RELIABLE, raw bytes as the nodes send them), between two processes and within
  one process, with ``SingleThreadedExecutor`` and ``EventsExecutor`` (median and p99 over
  :data:`PINGS` round trips after a warm-up);
* **lockstep step time**: wall time per plant step of the real graph, all four nodes in one process
  (one Context, one EventsExecutor) and each node its own process (``run_graph``; the median of
  :data:`LOCKSTEP_RUNS` runs of 5 s, each set against a two-process EventsExecutor ping-pong
  measured right before it: the goal's ratio is the median over these pairs; all within the
  road's preload of :data:`~halfcar_ros.topics.ROAD_PRELOAD_ROWS` rows), and one multi-process run twice as long as
  the preload with its two phases side by side (``multi_process_long_run``: beyond the preload the
  road rows come in bursts while the plant steps; no goal, for the record), and
  :data:`LOCKSTEP_FIFO_RUNS` runs with the plant and the controller under SCHED_FIFO, each against
  a ping-pong under SCHED_FIFO (``multi_process_sched_fifo``; like for like, no goal);
* **realtime**: the plant's 1 kHz period error p50 / p99 / max and deadline misses over
  ``--realtime-seconds`` of ``run_graph --mode realtime`` (plus the command age): once with normal
  scheduling, :data:`REALTIME_RUNS` times with the default (SCHED_FIFO), the median run reported
  with every run's miss fraction.

Goals (issue 3): multi-process lockstep step time <= 1.5 x the best two-process ping-pong; realtime
p99 period error <= 0.5 ms with <= 0.1 % deadline misses.  ROS_DOMAIN_IDs 90..97 are used
(:data:`DOMAIN_BASE`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.nodes.middleware import use_halfcar_dds_profile
from halfcar_ros.topics import ROAD_PRELOAD_ROWS

PINGS = 2000
#: lockstep runs of the default graph (the median is reported) and realtime runs of the default scheduling.
LOCKSTEP_RUNS = 5
REALTIME_RUNS = 3
#: lockstep runs with the plant and the controller under SCHED_FIFO :data:`FIFO_PRIORITY`, each
#: against a ping-pong under SCHED_FIFO (no goal; what ``run_graph --fifo-priority`` buys).
LOCKSTEP_FIFO_RUNS = 3
FIFO_PRIORITY = 50
#: ROS_DOMAIN_IDs DOMAIN_BASE .. DOMAIN_BASE + 7 are used ($HALFCAR_BENCH_DOMAIN_BASE, default 90).
DOMAIN_BASE = int(os.environ.get("HALFCAR_BENCH_DOMAIN_BASE", "90"))
WARMUP = 200
PING_TOPIC = "/bench/ping"
PONG_TOPIC = "/bench/pong"
_ROOT = Path(__file__).resolve().parent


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
    the other network namespace: halfcar_ros.bench.two_hosts).
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from halfcar_ros.topics import STATE

    proc = None
    context = _init(domain, discovery if two_processes else "OFF")
    node = rclpy.create_node("bench_ping", context=context)
    executor = _executor(kind, context)
    pong_node = None
    if two_processes:
        env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": discovery}
        command = [sys.executable, "-m", "halfcar_ros.bench.graph", "pong", kind, str(domain), "600", discovery]
        proc = (launch_ponger or _launch_here)(command, env)
    else:
        pong_node = _make_ponger(context)
        executor.add_node(pong_node)
    got: list[bytes] = []
    pub = node.create_publisher(Float64MultiArray, PING_TOPIC, _qos())
    sub = node.create_subscription(Float64MultiArray, PONG_TOPIC, got.append, _qos(), raw=True)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 60
        while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if pub.get_subscription_count() < 1:
            raise RuntimeError("ping-pong: the ponger did not appear")
        row = np.zeros(STATE.size)
        rtts: list[float] = []
        for i in range(WARMUP + pings):
            row[1] = float(i)
            blob = STATE.encode(row)
            got.clear()
            t0 = time.perf_counter()
            pub.publish(blob)
            limit = t0 + 2.0
            while not got and time.perf_counter() < limit:
                executor.spin_once(timeout_sec=0.5)
            if not got:
                raise RuntimeError(f"ping-pong: no answer to ping {i}")
            if i >= WARMUP:
                rtts.append(time.perf_counter() - t0)
        us = np.asarray(rtts) * 1e6
        result = {
            "median_us": float(np.median(us)),
            "p99_us": float(np.percentile(us, 99)),
            "mean_us": float(us.mean()),
            "sched_policy": float(os.sched_getscheduler(0)),
        }
        if proc is not None:
            result["ponger_sched_policy"] = float(os.sched_getscheduler(proc.pid))
        return result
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


def _launch_here(command: list[str], env: dict[str, str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen(command, env=env, cwd=str(_ROOT.parent.parent))


def ping_pong_fifo_main(priority: int, domain: int, pings: int) -> int:
    """``bench_graph ping-fifo P DOMAIN PINGS``: a two-process EventsExecutor ping-pong with both
    processes under SCHED_FIFO ``P`` (the ponger inherits it); prints the result as JSON, exit 3
    if SCHED_FIFO is not permitted."""
    from halfcar_ros.nodes.scheduling import drop_realtime_priority

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        print(f"bench_graph: SCHED_FIFO {priority} not permitted: {exc}", file=sys.stderr)
        return 3
    result = ping_pong("events", True, domain, pings, before_teardown=drop_realtime_priority)
    print(json.dumps(result))
    return 0


def ping_pong_fifo(priority: int, domain: int, pings: int) -> dict[str, float] | None:
    """:func:`ping_pong_fifo_main` in a fresh process; None where SCHED_FIFO is not permitted."""
    result = subprocess.run(
        [sys.executable, "-m", "halfcar_ros.bench.graph", "ping-fifo", str(priority), str(domain), str(pings)],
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


def _params_file() -> str:
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("halfcar_ros")) / "config" / "halfcar.yaml"
        if path.is_file():
            return str(path)
    except Exception:
        pass
    return str(_ROOT.parent.parent / "config" / "halfcar.yaml")


def lockstep_inprocess(duration: float, domain: int) -> dict[str, float]:
    from halfcar_ros.nodes.inprocess import run_inprocess

    result = run_inprocess(
        _params_file(), {"sim.duration": duration, "sim.mode": "lockstep"}, domain_id=domain, collect=False
    )
    plant = result.summaries["plant_simulator"]
    return {"step_time_us": float(plant["step_time_us"]), "steps": float(plant["steps_done"])}


def run_graph(
    mode: str, duration: float, domain: int, fifo_priority: int | None = 0, stall_probe: bool = False
) -> dict[str, Any]:
    """One ``run_graph`` run; the plant's summary (``fifo_priority`` None: the nodes' default
    scheduling; ``stall_probe``: with ``--stall-probe``, its ``machine_stalls`` under that key)."""
    from halfcar_ros.graph.processes import package_lib_dir

    with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
        out = Path(tmp) / "run"
        result = subprocess.run(
            [
                str(package_lib_dir() / "run_graph"),
                "--params", _params_file(), "--controller", "composite", "--mode", mode,
                "--duration", str(float(duration)), "--out", str(out), "--domain-id", str(domain),
                "--no-record", "--quiet",
                *(["--fifo-priority", str(fifo_priority)] if fifo_priority is not None else []),
                *(["--stall-probe"] if stall_probe else []),
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )  # fmt: skip
        if result.returncode != 0:
            raise RuntimeError(f"run_graph {mode} failed: {result.stderr.strip()}")
        summary = json.loads((out / "summary.json").read_text())
    plant: dict[str, Any] = summary["nodes"]["plant_simulator"]
    if "machine_stalls" in summary:
        plant["machine_stalls"] = summary["machine_stalls"]
    plant["controller_compute_us_mean"] = summary["nodes"]["controller"].get("compute_us_mean")
    steps = max(int(plant.get("steps_done") or 0), 1)
    plant["cpu_us_per_step"] = {
        name: round(1e6 * float(node["cpu_time_running_s"]) / steps, 1)
        for name, node in summary["nodes"].items()
        if node.get("cpu_time_running_s")
    }
    return plant


def _realtime_stall_probed(rt_s: float, runs: int) -> dict[str, Any]:
    """Where the misses come from: default realtime runs with ``run_graph --stall-probe``.

    Separate from the goal's runs, which run unprobed: the probe's own wake-ups (2000 per second
    per CPU at SCHED_FIFO 99) change the conditions a little.  Per run: the plant's miss fraction,
    the part of it outside machine stalls (deadline-miss episodes that overlapped no probe gap),
    the stalls the probes saw and the share of the run their gap windows covered.
    """
    rows = []
    for _ in range(runs):
        plant = run_graph("realtime", rt_s, DOMAIN_BASE + 7, fifo_priority=None, stall_probe=True)
        stalls = plant.get("machine_stalls") or {}
        probes = stalls.get("probes") or []
        rows.append(
            {
                "deadline_miss_fraction": plant.get("deadline_miss_fraction"),
                "deadline_miss_fraction_outside_machine_stalls": stalls.get(
                    "deadline_miss_fraction_outside_machine_stalls"
                ),
                "miss_episodes": stalls.get("episodes"),
                "miss_episodes_in_machine_stalls": stalls.get("episodes_in_machine_stalls"),
                "period_error_p99_ms": plant.get("period_error_p99_ms"),
                "machine_stalls_seen": stalls.get("gaps"),
                "machine_stall_max_ms": stalls.get("gap_max_ms"),
                "probe_gap_coverage": stalls.get("probe_gap_coverage"),
                "probe_scheduling": sorted({str(p.get("scheduling")) for p in probes}),
            }
        )
    return {"runs": rows}


def _lockstep_sched_fifo(lock_s: float, pings: int, normal_steps: list[float]) -> dict[str, Any]:
    """The default graph (normal scheduling) is the goal's figure; this is the same comparison with
    the plant and the controller under SCHED_FIFO, set against a ping-pong whose two processes run
    under SCHED_FIFO too (like for like: SCHED_FIFO shortens the bare round trip as well).  For the
    record: how much faster a lockstep run gets with ``run_graph --fifo-priority``."""
    pairs: list[dict[str, float]] = []
    for _ in range(LOCKSTEP_FIFO_RUNS):
        baseline = ping_pong_fifo(FIFO_PRIORITY, DOMAIN_BASE + 6, pings)
        if baseline is None:
            return {"skipped": f"SCHED_FIFO {FIFO_PRIORITY} is not permitted here"}
        plant = run_graph("lockstep", lock_s, DOMAIN_BASE + 5, fifo_priority=FIFO_PRIORITY)
        step = float(plant["step_time_us"])
        rtt = baseline["median_us"]
        pairs.append({"ping_pong_us": rtt, "step_time_us": step, "ratio": step / rtt})
    steps = [pair["step_time_us"] for pair in pairs]
    return {
        "priority": FIFO_PRIORITY,
        "step_time_us_by_run": steps,
        "ping_pong_us_by_run": [pair["ping_pong_us"] for pair in pairs],
        "ratio_by_run": [pair["ratio"] for pair in pairs],
        "ratio_median": float(np.median([pair["ratio"] for pair in pairs])),
        "step_time_over_normal_scheduling": float(np.median(steps) / np.median(normal_steps)),
    }


def _median_run(runs: list[dict[str, Any]], values: list[float]) -> dict[str, Any]:
    """The run whose value is the median (the upper one of an even count)."""
    return runs[int(np.argsort(values)[len(values) // 2])]


def run(out: str | Path | None = None, realtime_seconds: float = 30.0, quick: bool = False) -> dict[str, Any]:
    """Every figure of the module docstring, as a dict (also written to ``<out>/bench_graph.json``)."""
    pings = 300 if quick else PINGS
    lock_s = 1.0 if quick else 5.0
    results: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}}
    pp: dict[str, Any] = {}
    for i, (kind, two) in enumerate((k, t) for t in (True, False) for k in ("single", "events")):
        key = f"{'two_processes' if two else 'one_process'}_{kind}"
        pp[key] = ping_pong(kind, two, DOMAIN_BASE + i, pings)
    results["ping_pong"] = pp
    lock: dict[str, Any] = {"duration_s": lock_s}
    lock["one_process"] = lockstep_inprocess(lock_s, DOMAIN_BASE + 4)
    # LOCKSTEP_RUNS runs, each right after a fresh two-process EventsExecutor ping-pong: this VM's
    # speed drifts by 10-20 % within minutes (the same code gave 301-308 us at 08:26 and 356-364 us
    # at 08:31), so each run is set against the baseline measured next to it; the median ratio
    # is the figure, every pair is reported
    runs: list[dict[str, Any]] = []
    pairs: list[dict[str, float]] = []
    for _ in range(1 if quick else LOCKSTEP_RUNS):
        baseline = ping_pong("events", True, DOMAIN_BASE + 6, pings)["median_us"]
        runs.append(run_graph("lockstep", lock_s, DOMAIN_BASE + 5, fifo_priority=None))
        step = float(runs[-1]["step_time_us"])
        pairs.append({"ping_pong_us": baseline, "step_time_us": step, "ratio": step / baseline})
    ratios = [pair["ratio"] for pair in pairs]
    multi = _median_run(runs, ratios)
    lock["multi_process"] = {
        "step_time_us": multi.get("step_time_us"),
        "step_time_us_by_run": [pair["step_time_us"] for pair in pairs],
        "ping_pong_us_by_run": [pair["ping_pong_us"] for pair in pairs],
        "ratio_by_run": ratios,
        "controller_compute_us_mean": multi.get("controller_compute_us_mean"),
        "cpu_us_per_step_by_process": multi.get("cpu_us_per_step"),
    }
    best_pp = min(pp["two_processes_single"]["median_us"], pp["two_processes_events"]["median_us"])
    # the goal's figure: the median over the pairs of (step time / the ping-pong measured next to it)
    lock["multi_over_best_two_process_ping_pong"] = float(np.median(ratios))
    lock["multi_over_the_first_ping_pong"] = float(multi["step_time_us"]) / best_pp
    if not quick:
        # beyond the road's preload (ROAD_PRELOAD_ROWS steps) the rows come in bursts while the
        # plant steps: one run twice as long, its two phases side by side (no goal; for the record)
        from halfcar_ros.core.params import load_params

        long_s = 2 * ROAD_PRELOAD_ROWS / load_params(_params_file()).sim.rate_hz
        baseline = ping_pong("events", True, DOMAIN_BASE + 6, pings)["median_us"]
        plant = run_graph("lockstep", long_s, DOMAIN_BASE + 5, fifo_priority=None)
        lock["multi_process_long_run"] = {
            "duration_s": long_s,
            "ping_pong_us": baseline,
            "step_time_us_preloaded": plant.get("step_time_us_preloaded"),
            "step_time_us_beyond_preload": plant.get("step_time_us_beyond_preload"),
            "beyond_preload_over_ping_pong": float(plant.get("step_time_us_beyond_preload", 0.0)) / baseline,
        }
    if not quick:
        lock["multi_process_sched_fifo"] = _lockstep_sched_fifo(lock_s, pings, [p["step_time_us"] for p in pairs])
    lock["goal_ratio_max"] = 1.5
    lock["goal_met"] = lock["multi_over_best_two_process_ping_pong"] <= 1.5
    results["lockstep"] = lock
    rt_s = 5.0 if quick else realtime_seconds
    keys = (
        "period_error_p50_ms",
        "period_error_p99_ms",
        "period_error_max_ms",
        "lateness_p99_ms",
        "lateness_max_ms",
        "deadline_misses",
        "deadline_miss_fraction",
        "command_age_p50_ms",
        "command_age_p99_ms",
        "command_age_max_ms",
        "fallback_steps",
        "road_holds",
        "ticks",
        "scheduling",
        "gc_collections_by_generation",
        "gc_pause_max_ms",
        "cpu_us_per_step",
    )
    realtime: dict[str, Any] = {
        "duration_s": rt_s,
        "rate_hz": 1000.0,
        "goal_p99_ms_max": 0.5,
        "goal_miss_fraction_max": 0.001,
    }
    # normal scheduling for every node, and the default: the plant under SCHED_FIFO 50 where
    # permitted, the controller at 49 (sched_fifo_priority -1 = auto), the other nodes normal.  The
    # default REALTIME_RUNS times: the misses come in bursts (one stall of a few ms makes several
    # late ticks in a row) and vary from run to run; the run with the median miss count is the figure.
    plant = run_graph("realtime", rt_s, DOMAIN_BASE + 6, fifo_priority=0)
    realtime["normal_scheduling"] = {key: plant.get(key) for key in keys}
    rt_runs = [
        run_graph("realtime", rt_s, DOMAIN_BASE + 7, fifo_priority=None) for _ in range(1 if quick else REALTIME_RUNS)
    ]
    misses = [float(r.get("deadline_miss_fraction") or 0.0) for r in rt_runs]
    median_run = _median_run(rt_runs, misses)
    realtime["default_sched_fifo_auto"] = {key: median_run.get(key) for key in keys}
    realtime["default_sched_fifo_auto"]["deadline_miss_fraction_by_run"] = misses
    realtime["default_sched_fifo_auto"]["period_error_p99_ms_by_run"] = [r.get("period_error_p99_ms") for r in rt_runs]
    default = realtime["default_sched_fifo_auto"]
    realtime["goal_met"] = bool(
        (default.get("period_error_p99_ms") or 1e9) <= 0.5 and (default.get("deadline_miss_fraction") or 0.0) <= 0.001
    )
    realtime["stall_probed"] = _realtime_stall_probed(rt_s, 1 if quick else REALTIME_RUNS)
    results["realtime"] = realtime
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "bench_graph.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    return results


def run_benchmark(quick: bool = False, realtime_seconds: float = 30.0) -> dict[str, Any]:
    """The entry point of ``make bench`` (``halfcar_ros.bench``): :func:`run` without writing a file."""
    return run(None, realtime_seconds, quick)


def main(argv: list[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["ping-fifo"]:
        return ping_pong_fifo_main(int(args_list[1]), int(args_list[2]), int(args_list[3]))
    if args_list[:1] == ["pong"]:
        seconds = float(args_list[3]) if len(args_list) > 3 else 600.0
        return pong_main(args_list[1], int(args_list[2]), seconds, *args_list[4:5])
    parser = argparse.ArgumentParser(prog="bench_graph", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--out", help="folder for bench_graph.json")
    parser.add_argument("--realtime-seconds", type=float, default=30.0)
    parser.add_argument("--quick", action="store_true", help="fewer pings, 1 s lockstep, 5 s realtime")
    args = parser.parse_args(args_list)
    print(json.dumps(run(args.out, args.realtime_seconds, args.quick), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
