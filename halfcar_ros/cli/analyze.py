"""``analyze``: metrics, the paper's figures and its claims, from recorded runs.

    analyze runs/passive runs/conventional runs/composite --out runs/report

Each BAG is a rosbag2 directory (or a single ``.mcap`` file) written by ``simulate``, ``run_graph``
or the ``recorder``.  Writes into ``--out``: ``metrics.json`` (every metric with its unit, per run,
with the controller, road and parameters), ``metrics.md`` (a table, runs as columns), ``claims.md``
(each claim of the paper's abstract: holds / does not hold / not decided, with the numbers) and the
PNG figures.

Output folder: created if missing.  An existing, non-empty ``--out`` is refused (exit 2) unless
``--force`` is given; ``--force`` overwrites the files this tool writes and leaves anything else in
the folder alone.  A missing bag or a file that is not a bag: one line on stderr, exit 2.  Progress
lines go to stderr (``--quiet`` silences them); the claim verdicts are printed on stdout.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from halfcar_ros.cli.common import OneLineParser, UsageError, run_main
from halfcar_ros.core.params import ParamError


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="analyze", description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories (or .mcap files) of runs")
    parser.add_argument("--out", required=True, help="output folder for metrics.json, metrics.md, claims.md, figures")
    parser.add_argument("--force", action="store_true", help="write into an existing non-empty --out")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def check_out_dir(out: Path, force: bool) -> None:
    """Refuse a file, or a non-empty folder unless ``force``."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UsageError(f"--out {out}: folder exists and is not empty; choose another or pass --force to overwrite")


def run(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    started = time.monotonic()

    def say(text: str) -> None:
        if not args.quiet:
            print(f"[analyze {time.monotonic() - started:5.1f} s] {text}", file=sys.stderr, flush=True)

    out = Path(args.out)
    check_out_dir(out, args.force)
    for bag in args.bags:
        if not Path(bag).exists():
            raise UsageError(f"bag '{bag}': no such file or folder")
    from halfcar_ros.analysis.report import analyze_runs
    from halfcar_ros.analysis.runs import load_run, unique_names

    runs = []
    for i, bag in enumerate(args.bags, 1):
        say(f"loading {i}/{len(args.bags)}: {bag}")
        try:
            run_ = load_run(bag)
        except ParamError:
            raise  # BagError included: already one line naming the bag
        except Exception as exc:  # a corrupt or foreign file may fail anywhere in the parser
            raise UsageError(
                f"bag '{bag}': cannot be read as a rosbag2/MCAP bag ({type(exc).__name__}: {exc})"
            ) from None
        if "/halfcar/state" not in run_.topics:
            raise UsageError(f"bag '{bag}': has no /halfcar/state topic (topics: {', '.join(run_.topics) or 'none'})")
        runs.append(run_)
    unique_names(runs)
    try:
        doc = analyze_runs(runs, out, figures=not args.no_figures, progress=say)
    except ValueError as exc:  # a topic lacking fields or samples: name it in one line
        raise UsageError(f"analysis failed: {exc}") from None
    claims = doc.get("claims", [])
    if isinstance(claims, list):
        for scenario in claims:
            print(f"scenario: {scenario['scenario']}")
            for claim in scenario["claims"]:
                print(f"  {claim['verdict']:>13s}: {claim['statement']}")
    print(
        f"wrote {out / 'metrics.json'}, {out / 'metrics.md'}, {out / 'claims.md'}"
        + ("" if args.no_figures else f" and {len(doc.get('figures', []))} figures")
    )  # type: ignore[arg-type]
    say("done")
    return 0


def main(argv: list[str] | None = None) -> None:
    """Console entry point: exit 0, or 2 with one line on bad input."""
    run_main(run, argv)


if __name__ == "__main__":
    main()
