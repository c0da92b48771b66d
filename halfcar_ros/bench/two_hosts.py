"""The two-host benchmark: the lockstep step against the two-host ping-pong, and the realtime command age.

The ping-pong of :func:`halfcar_ros.bench.ping_pong.ping_pong` (the same message, QoS, warm-up
and statistics), with the pinger in the ``rig`` namespace of a :class:`~halfcar_ros.graph.netns.Link`
and the ponger in ``ecu``, both on the UDPv4-only profile (:mod:`halfcar_ros.graph.dds_env`):
every round trip crosses the veth twice.

    python -m halfcar_ros.bench.two_hosts [--pings N] [--discovery subnet|static]

(as root, after ``source install/setup.bash``).  The pinger is a process of its own (this
process is in the host's namespace); ``ping`` is its entry point.

``make bench``'s ``two_hosts`` section (:func:`run_benchmark`): :data:`LOCKSTEP_RUNS` times a
ping-pong over a new link and, right after it, ``run_graph --two-hosts`` lockstep over another
link made the same way, once per form of the rig (:data:`FORMS`; goal: the median of the step /
round trip <= 1.5), and one ``run_graph --two-hosts`` realtime run with the defaults (command
age p50 / p99, passive steps).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

from halfcar_ros.bench.graph_run import run_graph_once
from halfcar_ros.graph.dds_env import DEFAULT_DISCOVERY, DISCOVERY_CHOICES, DISCOVERY_RANGE, link_env, two_host_env
from halfcar_ros.graph.netns import ADDRESSES, Link, LinkError

#: Inside the link's own namespaces no other DDS participant exists: any domain id is private.
DOMAIN_ID = 15
PINGS = 2000
#: ping-pong / lockstep pairs of the bench section (the median ratio is the goal's figure).
LOCKSTEP_RUNS = 5
#: the rig's forms, each run right after the same ping-pong: a process per node, or its three as one
FORMS: dict[str, tuple[str, ...]] = {"separate": (), "composed": ("--composed",)}
REALTIME_KEYS = ("command_age_p50_ms", "command_age_p99_ms", "command_age_max_ms", "fallback_steps",
                 "deadline_miss_fraction", "period_error_p99_ms", "ticks")  # fmt: skip
_PACKAGE_PARENT = Path(__file__).resolve().parents[2]


def two_host_ping_pong(
    pings: int = PINGS, kind: str = "events", discovery: str = DEFAULT_DISCOVERY, link: Link | None = None
) -> dict[str, Any]:
    """Round-trip times [us] (median, p99, mean) of ``pings`` ping-pongs across a link (a new one,
    removed at the end, unless ``link`` is given), and the UDP packets that crossed it."""
    if discovery not in DISCOVERY_CHOICES:
        raise ValueError(f"discovery {discovery!r}: allowed: {', '.join(DISCOVERY_CHOICES)}")
    own = link is None
    link = Link.create() if link is None else link
    try:
        before = link.counters()
        command = [sys.executable, "-m", "halfcar_ros.bench.two_hosts", "ping", link.names["ecu"], kind,
                   str(pings), discovery]  # fmt: skip
        result = subprocess.run(
            link.command("rig", command),
            env=link_env(os.environ, link, "rig", DOMAIN_ID, discovery),
            capture_output=True,
            text=True,
            timeout=120 + pings * 0.1,
            cwd=str(_PACKAGE_PARENT),
        )
        if result.returncode != 0:
            raise LinkError(f"two-host ping-pong failed: {result.stderr.strip()[-2000:]}")
        out: dict[str, Any] = json.loads(result.stdout.strip().splitlines()[-1])
        after = link.counters()
    finally:
        if own:
            link.remove()
    out.update(
        pings=pings,
        kind=kind,
        discovery=discovery,
        udp_packets_rig_to_ecu=after.ecu.udp_in_packets - before.ecu.udp_in_packets,
        udp_packets_ecu_to_rig=after.rig.udp_in_packets - before.rig.udp_in_packets,
    )
    return out


def two_host_run(mode: str, duration: float, *extra: str) -> dict[str, Any]:
    """One ``run_graph --two-hosts`` run (no recorder, as the one-host bench runs); its summary, with ``failed``
    (None, or the run's error line) and ``kept`` (a failed run's folder).  Only a run that wrote no summary
    raises."""
    run = run_graph_once(
        ["--params", str(_PACKAGE_PARENT / "config" / "halfcar.yaml"), "--controller", "composite", "--mode", mode,
         "--duration", str(duration), "--domain-id", str(DOMAIN_ID), "--two-hosts", "--no-record", "--quiet", *extra],
        f"--two-hosts {mode}",
        record=False,
        error=LinkError,
    )  # fmt: skip
    summary = run.summary
    summary["failed"] = run.failed
    summary["kept"] = run.kept
    return summary


def lockstep_figure(pairs: list[dict[str, Any]], duration_s: float) -> dict[str, Any]:
    """The median ratio over the runs that completed; the goal is not met when a run failed (``failures``)."""
    ratios = [p["ratio"] for p in pairs if p["failed"] is None]
    failures = [p["failed"] for p in pairs if p["failed"] is not None]
    ratio = float(statistics.median(ratios)) if ratios else None
    return {
        "duration_s": duration_s,
        "step_time_us_by_run": [p["step_time_us"] for p in pairs],
        "ping_pong_us_by_run": [p["ping_pong_us"] for p in pairs],
        "ratio_by_run": [p["ratio"] for p in pairs],
        "step_over_two_host_ping_pong": ratio,
        "failures": failures,
        "goal_ratio_max": 1.5,
        "goal_met": ratio is not None and ratio <= 1.5 and not failures,
    }


def run_benchmark(quick: bool = False) -> dict[str, Any]:
    """The ``two_hosts`` section of ``make bench`` (see the module docstring)."""
    pings, lock_s, rt_s = (300, 1.0, 3.0) if quick else (PINGS, 5.0, 10.0)
    pairs: dict[str, list[dict[str, Any]]] = {form: [] for form in FORMS}
    for _ in range(1 if quick else LOCKSTEP_RUNS):
        rtt = two_host_ping_pong(pings)["median_us"]
        for form, extra in FORMS.items():
            run = two_host_run("lockstep", lock_s, *extra)
            step = None if run["failed"] else float(run["nodes"]["plant_simulator"]["step_time_us"])
            ratio = None if step is None else step / rtt
            pairs[form].append({"ping_pong_us": rtt, "step_time_us": step, "ratio": ratio, "failed": run["failed"]})
    realtime = two_host_run("realtime", rt_s)
    plant = realtime["nodes"].get("plant_simulator") or {}
    verdict = (realtime.get("two_hosts") or {}).get("link_verdict") or {}
    return {
        "lockstep": lockstep_figure(pairs["separate"], lock_s),
        "lockstep_composed": lockstep_figure(pairs["composed"], lock_s),
        "realtime": {
            "failed": realtime["failed"],
            "duration_s": rt_s,
            "command_timeout_ms": verdict.get("command_timeout_ms"),
            **{key: plant.get(key) for key in REALTIME_KEYS},
            "link_carried_the_streams": verdict.get("carried"),
        },
    }


def ping_main(ecu_namespace: str, kind: str, pings: int, discovery: str) -> int:
    """The pinger (in ``rig``): :func:`halfcar_ros.bench.ping_pong.ping_pong` with its ponger started in ``ecu``."""
    from halfcar_ros.bench.ping_pong import ping_pong

    ecu_env = two_host_env(os.environ, int(os.environ["ROS_DOMAIN_ID"]), ADDRESSES["rig"], discovery)

    def launch_in_ecu(command: list[str], _env: dict[str, str]) -> subprocess.Popen[bytes]:
        return subprocess.Popen(["ip", "netns", "exec", ecu_namespace, *command], env=ecu_env, cwd=str(_PACKAGE_PARENT))

    result = ping_pong(kind, True, int(os.environ["ROS_DOMAIN_ID"]), pings, discovery=DISCOVERY_RANGE,
                       launch_ponger=launch_in_ecu)  # fmt: skip
    print(json.dumps(result), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["ping"]:
        return ping_main(args_list[1], args_list[2], int(args_list[3]), args_list[4])
    parser = argparse.ArgumentParser(
        prog="python -m halfcar_ros.bench.two_hosts", description=__doc__.splitlines()[0] if __doc__ else None
    )
    parser.add_argument("--pings", type=int, default=PINGS)
    parser.add_argument("--discovery", choices=DISCOVERY_CHOICES, default=DEFAULT_DISCOVERY)
    args = parser.parse_args(args_list)
    print(json.dumps(two_host_ping_pong(args.pings, discovery=args.discovery), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
