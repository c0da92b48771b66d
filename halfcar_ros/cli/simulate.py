"""``simulate``: the offline closed loop, recorded to a rosbag2 (MCAP) directory.

    simulate --params config/halfcar.yaml --controller composite --duration 5 --out runs/composite

Writes the same topics and layouts as the node graph (``/halfcar/road``, ``/halfcar/state``,
``/halfcar/command``, ``/halfcar/controller_state``, ``/halfcar/power`` and ``/clock``), with bag
time stamps equal to simulation time, and prints the run's metrics.  An existing ``--out`` is an
error, never overwritten; bad parameters give one line and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from halfcar_ros.cli.common import OneLineParser, UsageError, run_main
from halfcar_ros.core.params import ALGORITHMS, Params, ParamValue, load_params
from halfcar_ros.core.plant import PlantDivergedError
from halfcar_ros.core.simulation import ProgressCallback, RunResult, simulate


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="simulate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", required=True, help="ROS 2 params file (e.g. config/halfcar.yaml)")
    parser.add_argument("--controller", choices=ALGORITHMS, help="control law (default: controller.algorithm)")
    parser.add_argument("--duration", type=float, help="simulated seconds (default: sim.duration)")
    parser.add_argument("--out", help="output bag directory (must not exist); without it nothing is recorded")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    return parser


def resolve_params(args: argparse.Namespace) -> Params:
    """Load and validate the params file with the command-line overrides applied."""
    overrides: dict[str, ParamValue] = {}
    if args.controller is not None:
        overrides["controller.algorithm"] = args.controller
    if args.duration is not None:
        overrides["sim.duration"] = float(args.duration)
    return load_params(args.params, node="simulate", overrides=overrides)


def _progress_printer(label: str, duration: float) -> ProgressCallback:
    """On a terminal one line rewritten in place; otherwise (a log file, a pipe) whole lines."""
    on_terminal = sys.stderr.isatty()
    tenths_shown = [-1]  # not on a terminal: a line per tenth of the run

    def progress(k: int, n: int) -> None:
        text = f"[simulate] {label}: t = {duration * k / max(n, 1):6.2f} / {duration:.2f} s"
        if on_terminal:
            sys.stderr.write("\r" + text + ("\n" if k == n else ""))
        elif (tenth := 10 * k // max(n, 1)) != tenths_shown[0]:
            tenths_shown[0] = tenth
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    return progress


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    params = resolve_params(args)
    out = Path(args.out) if args.out else None
    if out is not None:
        from halfcar_ros.bag.record import check_output_dir

        check_output_dir(out)
    if args.duration is not None and args.duration <= 0:
        raise UsageError(f"--duration must be positive, got {args.duration}")
    from halfcar_ros.core.roads import make_road, road_coverage_warning

    road_warning = road_coverage_warning(make_road(params), params)
    if road_warning is not None:
        print(f"simulate: warning: {road_warning}", file=sys.stderr, flush=True)
    progress = None if args.quiet else _progress_printer(params.controller.algorithm, params.sim.duration)
    try:
        result = simulate(params, progress=progress)
    except PlantDivergedError as exc:
        raise UsageError(f"{params.source}: {exc}") from None
    if out is not None:
        from halfcar_ros.bag.record import write_run

        write_run(result, out, mode="offline")
    print_summary(result, out)
    return 0


def print_summary(result: RunResult, out: Path | None) -> None:
    """Print the run's key metrics (one table) and where the bag went."""
    from halfcar_ros.core.metrics import run_metrics

    metrics = run_metrics(result.as_fields(), result.params)
    algorithm = result.params.controller.algorithm
    print(
        f"{algorithm}: {result.params.sim.duration:g} s simulated in {result.wall_time_s:.2f} s "
        f"({result.realtime_factor:.0f}x real time)"
    )
    for name, entry in metrics.items():
        print(f"  {name:32s} {entry['value']:>14.6g} {entry['unit']}")
    if out is not None:
        print(f"bag: {out}")


def main(argv: list[str] | None = None) -> None:
    """Console entry point: exit 0, or 2 with one line on bad input."""
    run_main(run, argv)


if __name__ == "__main__":
    main()
