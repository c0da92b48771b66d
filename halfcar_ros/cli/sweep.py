"""``sweep``: where the paper's claims hold, over a grid or a sample of scenarios, on Dask.

    sweep GRID.yaml --out DIR [--workers N] [--scheduler ADDRESS] [--quiet]

Runs every scenario of the grid file (see :mod:`halfcar_ros.sweep.grid`) with each of its
controllers through the batch engine, and writes ``DIR/results.parquet`` and ``DIR/results.csv``
(one row per scenario x controller: axis values, every metric of ``analyze``, each claim's verdict
and margin), ``DIR/summary.md`` and its figures.  Tasks run on a local Dask cluster of ``N``
worker processes (default: one per core; ``--workers 0`` runs them in this process), or on the
existing cluster at ``--scheduler``.  Rerunning the same command resumes: finished chunks are
skipped.  Every grid value is validated before anything runs: one line and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from halfcar_ros.cli.common import OneLineParser, UsageError, run_main


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="sweep", description=__doc__.split("\n\n")[0])
    parser.add_argument("grid", help="grid file (YAML): base params file, controllers, axes and/or sample")
    parser.add_argument("--out", required=True, help="output folder (created; an existing sweep there is resumed)")
    parser.add_argument("--workers", type=int, help="local Dask worker processes (default: one per core; 0: none)")
    parser.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://127.0.0.1:8786")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers must be 0 or more, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise UsageError("--workers and --scheduler exclude each other (the cluster at --scheduler has its own)")
    from halfcar_ros.sweep.execute import run_sweep
    from halfcar_ros.sweep.grid import chunk_count, load_grid
    from halfcar_ros.sweep.report import write_report
    from halfcar_ros.sweep.store import Store

    grid = load_grid(args.grid)
    started = time.monotonic()
    grid.validate()
    runs = grid.size * len(grid.controllers)
    where = args.scheduler or (
        "this process" if args.workers == 0 else f"{args.workers or 'one per core'} local workers"
    )
    print(
        f"sweep: {grid.size} scenarios x {len(grid.controllers)} controllers = {runs} runs, "
        f"{chunk_count(grid)} tasks on {where} (validated in {time.monotonic() - started:.1f} s)",
        file=sys.stderr,
        flush=True,
    )
    store = Store(Path(args.out), grid.digest, grid.size, chunk_count(grid), grid.source)
    skipped = len(store.finished())
    if skipped:
        print(f"sweep: resuming, {skipped} of {chunk_count(grid)} tasks already done", file=sys.stderr, flush=True)
    started = time.monotonic()
    run_sweep(grid, store, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet)
    wall = time.monotonic() - started
    parquet, csv = store.merge(chunk_count(grid))
    summary = write_report(parquet, grid, Path(args.out))
    print(f"sweep: {runs} runs in {wall:.1f} s; results: {parquet}, {csv}; summary: {summary}")
    return 0


def main(argv: list[str] | None = None) -> None:
    """Console entry point: exit 0, or 2 with one line on bad input."""
    run_main(run, argv)


if __name__ == "__main__":
    main()
