"""Soak test: the node graph in realtime for minutes, recorded; nothing lost, memory flat, deadlines.

    python scripts/soak.py --minutes 10 --out runs/soak

Runs ``run_graph --mode realtime --record`` (every node its own process, as ``ros2 run`` starts
it, at ``sim.rate_hz``, default 1 kHz) for the given time and, meanwhile, samples every few
seconds the resident memory (``VmRSS`` of ``/proc/<pid>/status``) of every process of the run
(run_graph itself and each node it started).  Afterwards it compares

* **messages published per topic** (the node summaries: ``published`` when the nodes report it,
  else derived from ``msgs_out``: plant -> state, controller -> command and controller_state (half
  each), road_profile -> road, power_monitor -> power) against **messages in the bag** (counted by
  streaming the MCAP file, an independent count from the recorder's own);
* **memory growth** of every process from its first sample after the warm-up (default: the first
  minute, at most a quarter of the run) to its last sample while the run was still going;
* **deadline misses** (plant and controller wall-clock loops), period error, command age and the
  passive-fallback steps of the plant.

Goals (exit code 1 when one is missed, 0 when all are met; 2 on bad arguments):
no message lost on any topic; memory growth of every node process below ``--max-growth-pct``
(default 10 %) of its post-warm-up size -- or, if ``--max-growth-mb`` is given, below that many
MB, whichever is larger (a short soak's few MB of allocator noise are not a leak); the run
itself succeeded.  Deadline misses are reported against ``--max-miss-fraction`` (default 0.001)
but only fail the soak with ``--strict-deadlines`` (they measure the machine as much as the code).

Writes ``soak.json`` (everything, with the memory time series), ``soak.md`` (tables) and
``soak.png`` (memory over time) into ``--out``; the run itself (bag + logs) goes to ``--out/run``.
The memory sampling is :mod:`~halfcar_ros.bench.soak_memory`, the verdicts
:mod:`~halfcar_ros.bench.soak_report`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from halfcar_ros.bench.hogs import Hogs
from halfcar_ros.bench.soak_memory import MemorySampler
from halfcar_ros.bench.soak_report import NODE_NAMES, evaluate, figure, markdown
from halfcar_ros.cli.common import OneLineParser, UsageError, run_main

__all__ = ["NODE_NAMES", "build_parser", "main", "run"]


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="soak", description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="run length [min] (default 10)")
    parser.add_argument("--seconds", type=float, help="run length [s] (overrides --minutes)")
    parser.add_argument("--params", default=None, help="params file (default: config/halfcar.yaml of the package)")
    parser.add_argument("--controller", default="composite", help="controller.algorithm (default composite)")
    parser.add_argument("--out", required=True, help="output folder (must not exist)")
    parser.add_argument("--domain-id", type=int, default=120, help="ROS_DOMAIN_ID of the run (default 120)")
    parser.add_argument("--sample-period", type=float, default=2.0, help="memory sampling period [s] (default 2)")
    parser.add_argument(
        "--warmup", type=float, help="memory baseline this long after the plant's first step [s] (default min(60, T/4))"
    )
    parser.add_argument("--max-growth-pct", type=float, default=10.0, help="memory goal [%%] (default 10)")
    parser.add_argument("--max-growth-mb", type=float, default=0.0, help="alternative absolute memory goal [MB]")
    parser.add_argument("--max-miss-fraction", type=float, default=0.001, help="deadline-miss goal (default 0.001)")
    parser.add_argument("--strict-deadlines", action="store_true", help="fail the soak on the deadline goal too")
    parser.add_argument(
        "--stall-probe",
        action="store_true",
        help="run_graph --stall-probe: say how many deadline misses fell in machine stalls (the goal stays on all)",
    )
    parser.add_argument(
        "--hogs", type=int, default=0, help="CPU hogs (normal-priority busy loops) beside the run, e.g. 2: one per core"
    )
    parser.add_argument("--run-graph", default=None, help="run_graph executable (default: the installed one)")
    parser.add_argument("-p", "--param", action="append", default=[], help="extra NAME:=VALUE for run_graph")
    parser.add_argument("--quiet", action="store_true")
    return parser


def _default_params() -> Path:
    candidate = Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml"  # the repository
    if candidate.is_file():
        return candidate
    try:
        from ament_index_python.packages import get_package_share_directory

        shared = Path(get_package_share_directory("halfcar_ros")) / "config" / "halfcar.yaml"
    except Exception:  # not installed with colcon
        shared = candidate
    if shared.is_file():
        return shared
    raise UsageError("no --params given and config/halfcar.yaml not found")


def run_graph_command(args: argparse.Namespace, duration: float, run_dir: Path) -> list[str]:
    """The ``run_graph`` command line of the soak's run."""
    if args.run_graph:
        run_graph = [args.run_graph]
    else:
        from halfcar_ros.graph.processes import executable

        run_graph = [str(executable("run_graph"))]
    params = Path(args.params) if args.params else _default_params()
    command = [
        *run_graph,
        "--params", str(params), "--controller", args.controller, "--mode", "realtime",
        "--duration", repr(duration), "--out", str(run_dir), "--record", "--domain-id", str(args.domain_id),
        "--quiet", "--timeout", repr(duration + 180.0), *(["--stall-probe"] if args.stall_probe else []),
    ]  # fmt: skip
    for item in args.param:
        command += ["-p", item]
    return command


def checked(args: argparse.Namespace) -> tuple[float, float, Path]:
    """(duration, warm-up, out) from the arguments, or a UsageError naming the one that is wrong."""
    duration = float(args.seconds) if args.seconds is not None else 60.0 * float(args.minutes)
    if not duration > 0:
        raise UsageError(f"--seconds/--minutes: got {duration:g} s; allowed: a positive duration")
    if not args.sample_period > 0:
        raise UsageError(f"--sample-period {args.sample_period:g}: allowed: > 0")
    if args.hogs < 0:
        raise UsageError(f"--hogs {args.hogs}: allowed: an integer >= 0")
    out = Path(args.out)
    if out.exists():
        raise UsageError(f"--out {out}: already exists; choose a new folder")
    warmup = float(args.warmup) if args.warmup is not None else min(60.0, duration / 4)
    return duration, warmup, out


def watch(
    proc: subprocess.Popen[bytes], sampler: MemorySampler, period: float, say: Callable[[str], None], started: float
) -> None:
    """Sample memory every ``period`` s until ``proc`` ends, at seconds since ``started`` (``time.monotonic``);
    a line when all nodes are up, then every minute."""
    next_sample, next_note = started, started + 60.0
    while proc.poll() is None:
        now = time.monotonic()
        if now >= next_sample:
            next_sample += period
            if sampler.sample(now - started):
                say(f"all {len(NODE_NAMES)} nodes up after {now - started:.1f} s")
        if now >= next_note:
            next_note += 60.0
            say(f"{now - started:.0f} s")
        time.sleep(min(0.2, max(0.0, next_sample - time.monotonic())))


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    duration, warmup, out = checked(args)
    run_dir = out / "run"
    command = run_graph_command(args, duration, run_dir)
    try:
        out.mkdir(parents=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create the folder ({exc.strerror})") from None

    def say(text: str) -> None:
        if not args.quiet:
            print(f"[soak] {text}", file=sys.stderr, flush=True)

    say(f"{duration:g} s realtime, controller {args.controller}, domain {args.domain_id}, "
        f"{args.hogs} CPU hogs, out {out}")  # fmt: skip
    hogs = Hogs(args.hogs)
    hogs.start()
    started = time.monotonic()
    try:
        with (out / "run_graph.log").open("wb") as log:
            proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
            sampler = MemorySampler(proc.pid, NODE_NAMES)
            try:
                watch(proc, sampler, args.sample_period, say, started)
            except KeyboardInterrupt:
                proc.send_signal(2)
                proc.wait(timeout=60)
                raise
    finally:
        hogs.stop()
    report = evaluate(
        run_dir=run_dir,
        run_graph_code=proc.returncode,
        tracks=list(sampler.tracks.values()),
        all_up_at=sampler.all_up_at,
        last_up_at=sampler.last_up_at,
        warmup=warmup,
        started=started,
        args=args,
        duration=duration,
        wall=time.monotonic() - started,
    )
    (out / "soak.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    (out / "soak.md").write_text(markdown(report), encoding="utf-8")
    figure(report, out / "soak.png")
    for line in report["verdicts"]:
        say(line)
    say(f"report: {out / 'soak.md'}, figure: {out / 'soak.png'}")
    return 0 if report["ok"] else 1


def main(argv: list[str] | None = None) -> None:
    run_main(run, argv)


if __name__ == "__main__":
    main()
