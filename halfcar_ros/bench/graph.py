"""Benchmark of the node graph (a script, not a test): step time, CPU and realtime timing, each beside its baseline.

    python -m halfcar_ros.bench.graph [--out DIR] [--realtime-seconds 30] [--quick]

(after ``colcon build`` and ``source install/setup.bash``; ``make bench`` calls :func:`run_benchmark`).
Every graph run is a ``run_graph`` run with the nodes as separate processes (the default) and
composed in one process (``--composed``):

* **baselines** (:mod:`halfcar_ros.bench.ping_pong`): the two-process and one-process round trip
  with each executor, and the CPU both ends spend per round trip;
* **lockstep**: :data:`LOCKSTEP_RUNS` runs of each form without the recorder (the graph's own
  nodes, as the ping-pong is two of them) and as many recorded, each right after a two-process
  EventsExecutor ping-pong (this VM's speed drifts within minutes): the step time over that
  ping-pong (the median of the ratios is the figure), the CPU per step of every process and in
  total beside the ping-pong's CPU per round trip;
* **realtime** at 1 kHz, recorded, :data:`REALTIME_RUNS` runs of each form, alone and beside two CPU hogs
  (normal-priority busy loops, one per core): the plant's period error and deadline misses, the
  passive-fallback steps, the cores used by all processes (the run with the median miss fraction
  is the figure, every run's is listed); and a few runs with ``--stall-probe``, which say how many
  misses were the machine's.

A run that fails (a node that could not keep up with an overloaded machine) is a figure like the
others: its error line is listed beside its form's figures, which leave it out of the lockstep
medians, and that form's goals are not met.  Only a run that writes no summary ends the section.

Goals: lockstep CPU <= 400 us per step over the graph's processes (without the recorder, as
the figure it improves on); realtime <= 0.6 cores with the recorder; lockstep step <= 1.3 x the
two-process EventsExecutor ping-pong (without the recorder); realtime p99 period error <= 0.2 ms
and misses <= 0.1 %, with and without the hogs.  The recorded lockstep figures stand beside them.
ROS_DOMAIN_IDs 90..97 are used (:data:`DOMAIN_BASE`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_ros.bench.graph_run import run_graph_once
from halfcar_ros.bench.hogs import Hogs
from halfcar_ros.bench.ping_pong import PINGS, ping_pong

#: runs of each form: lockstep (the median ratio is reported), realtime (the median miss fraction).
LOCKSTEP_RUNS = 5
REALTIME_RUNS = 3
#: ROS_DOMAIN_IDs DOMAIN_BASE .. DOMAIN_BASE + 7 are used ($HALFCAR_BENCH_DOMAIN_BASE, default 90).
DOMAIN_BASE = int(os.environ.get("HALFCAR_BENCH_DOMAIN_BASE", "90"))
FORMS = ("separate", "composed")
GOALS = {
    "lockstep_cpu_us_per_step_max": 400.0,
    "realtime_cores_max": 0.6,
    "lockstep_over_ping_pong_max": 1.3,
    "realtime_p99_ms_max": 0.2,
    "realtime_miss_fraction_max": 0.001,
    "realtime_fallback_fraction_max": 0.005,
    "realtime_incomplete_bags_max": 0,
}
_ROOT = Path(__file__).resolve().parent
REALTIME_KEYS = (
    "period_error_p50_ms", "period_error_p99_ms", "period_error_max_ms", "lateness_p99_ms", "deadline_misses",
    "deadline_miss_fraction", "command_age_p50_ms", "command_age_p99_ms", "command_age_max_ms", "fallback_steps",
    "road_holds", "ticks", "scheduling",
)  # fmt: skip


def _params_file() -> str:
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("halfcar_ros")) / "config" / "halfcar.yaml"
        if path.is_file():
            return str(path)
    except Exception:
        pass
    return str(_ROOT.parent.parent / "config" / "halfcar.yaml")


def run_graph(
    mode: str,
    duration: float,
    domain: int,
    composed: bool = False,
    stall_probe: bool = False,
    record: bool = True,
    extra: Sequence[str] = (),
) -> dict[str, Any]:
    """One ``run_graph`` run: the plant's summary, with the run's ``cpu``, ``recording`` and ``failed``
    (None, or the run's error line from ``summary.json``) and, with ``stall_probe``, its ``machine_stalls``.

    A run that fails (on an overloaded machine: a node that could not keep up) is a measurement like
    any other; only a run that wrote no summary raises (the bench cannot measure it).  A failed run's
    folder (its nodes' logs and summaries, its bag) is kept for a person to read: its path is in
    ``kept`` and on stderr.  A run that succeeded leaves nothing behind.
    """
    run = run_graph_once(
        [
            "--params", _params_file(), "--controller", "composite", "--mode", mode,
            "--duration", str(float(duration)), "--domain-id", str(domain),
            "--record" if record else "--no-record", "--quiet", *(["--composed"] if composed else []),
            *(["--stall-probe"] if stall_probe else []), *extra,
        ],
        mode,
        record,
    )  # fmt: skip
    summary = run.summary
    plant: dict[str, Any] = dict(summary["nodes"].get("plant_simulator") or {})
    plant["cpu"] = summary["run"].get("cpu")
    plant["recording_complete"] = (summary["run"].get("recording") or {}).get("complete")
    plant["failed"] = run.failed
    plant["kept"] = run.kept
    if "machine_stalls" in summary:
        plant["machine_stalls"] = summary["machine_stalls"]
    return plant


def lockstep(form: str, seconds: float, runs: int, pings: int, record: bool) -> dict[str, Any]:
    """``runs`` lockstep runs of ``form``, each right after a two-process EventsExecutor ping-pong."""
    rows = []
    for _ in range(runs):
        baseline = ping_pong("events", True, DOMAIN_BASE + 6, pings)
        plant = run_graph("lockstep", seconds, DOMAIN_BASE + 5, composed=form == "composed", record=record)
        rows.append(lockstep_row(plant, baseline))
    return lockstep_figure(rows, seconds * 1000.0)  # the params file's 1 kHz


def lockstep_row(plant: dict[str, Any], baseline: dict[str, Any]) -> dict[str, Any]:
    """One lockstep run beside the ping-pong right before it; a failed run has no step time and no CPU figure."""
    failed = plant.get("failed")
    cpu = plant.get("cpu") or {}
    step = None if failed else float(plant["step_time_us"])
    return {
        "ping_pong_us": baseline["median_us"],
        "ping_pong_cpu_us_per_round_trip": baseline["cpu_us_per_round_trip"],
        "step_time_us": step,
        "ratio": None if step is None else step / baseline["median_us"],
        "cpu_us_per_step": None if failed else cpu.get("per_step_us"),
        "cpu_s_by_process": None if failed else cpu.get("by_process"),
        "recording_complete": plant.get("recording_complete"),
        "failed": failed,
        "kept": plant.get("kept"),
    }


def lockstep_figure(rows: list[dict[str, Any]], steps: float) -> dict[str, Any]:
    """The medians over the runs that completed (None if none did); ``failures``: the others' error lines."""
    done = [row for row in rows if row["failed"] is None]
    ratios = [row["ratio"] for row in done]
    median = done[int(np.argsort(ratios)[len(ratios) // 2])] if done else None
    per_step = [float(row["cpu_us_per_step"] or "nan") for row in done]
    cpu = float(np.median(per_step)) if done else None
    pong_cpu = float(np.median([row["ping_pong_cpu_us_per_round_trip"] for row in rows]))
    return {
        "ratio_median": float(np.median(ratios)) if done else None,
        "cpu_us_per_step_median": cpu,
        "ping_pong_cpu_us_per_round_trip_median": pong_cpu,
        # the CPU per step in round trips' CPU: a figure the VM's speed moves far less than the microseconds
        "cpu_over_ping_pong_cpu": None if cpu is None or not pong_cpu else cpu / pong_cpu,
        "cpu_us_per_step_by_process": {
            name: round(1e6 * seconds / steps, 1)
            for name, seconds in ((median or {}).get("cpu_s_by_process") or {}).items()
        },
        "failures": [row["failed"] for row in rows if row["failed"] is not None],
        "runs": rows,
    }


def realtime(form: str, seconds: float, runs: int, hogs: int) -> dict[str, Any]:
    """``runs`` recorded realtime runs of ``form`` beside ``hogs`` CPU hogs: the median-miss run, every run."""
    found = []
    with Hogs(hogs):
        for _ in range(runs):
            found.append(run_graph("realtime", seconds, DOMAIN_BASE + 7, composed=form == "composed"))
    return realtime_figure(found)


def realtime_figure(found: list[dict[str, Any]]) -> dict[str, Any]:
    """The run with the median miss fraction (a run with none counts as the worst), every run's figures and
    the failed runs' error lines.  A failed run's figures are what its plant measured until it ended."""
    misses = [r.get("deadline_miss_fraction") for r in found]
    order = [float("inf") if m is None else float(m) for m in misses]
    median = found[int(np.argsort(order)[len(order) // 2])]
    out: dict[str, Any] = {key: median.get(key) for key in REALTIME_KEYS}
    out["cores"] = (median.get("cpu") or {}).get("cores")
    out["fallback_fraction"] = _fraction(median.get("fallback_steps"), median.get("ticks"))
    out["cores_by_run"] = [(r.get("cpu") or {}).get("cores") for r in found]
    out["cpu_s_by_process"] = (median.get("cpu") or {}).get("by_process")
    out["deadline_miss_fraction_by_run"] = misses
    out["period_error_p99_ms_by_run"] = [r.get("period_error_p99_ms") for r in found]
    out["fallback_steps_by_run"] = [r.get("fallback_steps") for r in found]
    out["recording_complete_by_run"] = [r.get("recording_complete") for r in found]
    out["failures"] = [r["failed"] for r in found if r.get("failed")]
    out["kept"] = [r["kept"] for r in found if r.get("kept")]
    return out


def _fraction(part: Any, whole: Any) -> float | None:
    """``part / whole``, or None when either is missing (a run that wrote no summary)."""
    return None if part is None or not whole else float(part) / float(whole)


def stall_probed(seconds: float, runs: int) -> dict[str, Any]:
    """Where the misses come from: realtime runs (separate processes) with ``--stall-probe``.

    Apart from the goal's runs, which run unprobed: the probes' own wake-ups (2000 per second per
    CPU at SCHED_FIFO 99) change the conditions a little.
    """
    rows = []
    for _ in range(runs):
        plant = run_graph("realtime", seconds, DOMAIN_BASE + 7, stall_probe=True)
        stalls = plant.get("machine_stalls") or {}
        outside = stalls.get("deadline_miss_fraction_outside_machine_stalls")
        rows.append({
            "deadline_miss_fraction": plant.get("deadline_miss_fraction"),
            "deadline_miss_fraction_outside_machine_stalls": outside,
            "miss_episodes": stalls.get("episodes"),
            "miss_episodes_in_machine_stalls": stalls.get("episodes_in_machine_stalls"),
            "machine_stalls_seen": stalls.get("gaps"),
            "machine_stall_max_ms": stalls.get("gap_max_ms"),
            "probe_gap_coverage": stalls.get("probe_gap_coverage"),
            "failed": plant.get("failed"),
            "kept": plant.get("kept"),
        })  # fmt: skip
    return {"runs": rows}


def verdicts(results: dict[str, Any]) -> dict[str, Any]:
    """Each goal: the figure (the default form's, and the composed form's), the bound, met or not.

    A goal is not met when its runs include a failed one (``failed_runs``), whatever the others show.
    """
    lock, rt = results["lockstep"], results["realtime"]
    out: dict[str, tuple[Any, float, int]] = {}
    for form in FORMS:
        failed = len(lock[form].get("failures") or [])
        out[f"lockstep_cpu_us_per_step[{form}]"] = (
            lock[form]["cpu_us_per_step_median"],
            GOALS["lockstep_cpu_us_per_step_max"],
            failed,
        )
        out[f"lockstep_over_ping_pong[{form}]"] = (
            lock[form]["ratio_median"],
            GOALS["lockstep_over_ping_pong_max"],
            failed,
        )
        for hogs in ("alone", "two_hogs"):
            run = rt[f"{form}_{hogs}"]
            key = f"[{form},{hogs}]"
            failed = len(run.get("failures") or [])
            complete = run.get("recording_complete_by_run") or [None]
            for name, value, bound in (
                ("cores", run["cores"], GOALS["realtime_cores_max"]),
                ("p99_ms", run["period_error_p99_ms"], GOALS["realtime_p99_ms_max"]),
                ("miss_fraction", run["deadline_miss_fraction"], GOALS["realtime_miss_fraction_max"]),
                ("fallback_fraction", run.get("fallback_fraction"), GOALS["realtime_fallback_fraction_max"]),
                ("incomplete_bags", sum(c is not True for c in complete), GOALS["realtime_incomplete_bags_max"]),
            ):
                out[f"realtime_{name}{key}"] = (value, bound, failed)
    return {
        name: {"value": v, "max": bound, "failed_runs": failed, "met": v is not None and v <= bound and not failed}
        for name, (v, bound, failed) in out.items()
    }


def run(out: str | Path | None = None, realtime_seconds: float = 30.0, quick: bool = False) -> dict[str, Any]:
    """Every figure of the module docstring, as a dict (also written to ``<out>/bench_graph.json``)."""
    pings = 300 if quick else PINGS
    lock_s = 1.0 if quick else 5.0
    rt_s = 5.0 if quick else realtime_seconds
    results: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}}
    results["ping_pong"] = {
        f"{'two_processes' if two else 'one_process'}_{kind}": ping_pong(kind, two, DOMAIN_BASE + i, pings)
        for i, (kind, two) in enumerate((k, t) for t in (True, False) for k in ("single", "events"))
    }
    results["lockstep"] = {"duration_s": lock_s}
    for form in FORMS:
        for record in (False, True):
            key = f"{form}_recorded" if record else form
            results["lockstep"][key] = lockstep(form, lock_s, 1 if quick else LOCKSTEP_RUNS, pings, record)
    results["realtime"] = {"duration_s": rt_s, "rate_hz": 1000.0}
    for hogs, label in ((0, "alone"), (2, "two_hogs")):
        for form in FORMS:
            results["realtime"][f"{form}_{label}"] = realtime(form, rt_s, 1 if quick else REALTIME_RUNS, hogs)
    results["realtime"]["stall_probed"] = stall_probed(rt_s, 1 if quick else REALTIME_RUNS)
    results["goals"] = verdicts(results)
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "bench_graph.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    return results


def run_benchmark(quick: bool = False, realtime_seconds: float = 30.0) -> dict[str, Any]:
    """The entry point of ``make bench`` (``halfcar_ros.bench``): :func:`run` without writing a file."""
    return run(None, realtime_seconds, quick)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m halfcar_ros.bench.graph", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None)
    parser.add_argument("--realtime-seconds", type=float, default=30.0)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    results = run(args.out, args.realtime_seconds, args.quick)
    print(json.dumps(results["goals"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
