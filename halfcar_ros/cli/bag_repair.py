"""``bag_repair BAGDIR``: make a recording cut short by a crash (e.g. SIGKILL) a complete rosbag2 bag.

    bag_repair runs/live_0

Keeps every complete message, rewrites the MCAP file with its summary (the original is kept as
``<name>.mcap.incomplete`` unless ``--no-backup``) and rebuilds ``metadata.yaml``; prints what it
recovered and what it dropped.  Exit 0 on success (also when there was nothing to repair), 2 with
one line when BAGDIR is not a bag.  See :mod:`halfcar_ros.bag.repair`.
"""

from __future__ import annotations

import argparse

from halfcar_ros.cli.common import OneLineParser, run_main


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="bag_repair", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", help="bag directory (metadata.yaml + .mcap) of an interrupted recording")
    parser.add_argument("--no-backup", action="store_true", help="delete the original MCAP file after the repair")
    return parser


def run(argv: list[str] | None = None) -> int:
    from halfcar_ros.bag.repair import repair_bag

    args = build_parser().parse_args(argv)
    report = repair_bag(args.bag, keep_original=not args.no_backup)
    for line in report.summary().splitlines():
        print(f"bag_repair: {args.bag}: {line}")
    return 0


def main(argv: list[str] | None = None) -> None:
    """Console entry point: exit 0, or 2 with one line if the directory is not a bag."""
    run_main(run, argv)


if __name__ == "__main__":
    main()
