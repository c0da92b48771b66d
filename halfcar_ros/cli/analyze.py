"""``analyze``: metrics, the paper's figures and its claims, from recorded runs.

    analyze runs/passive runs/conventional runs/composite --out runs/report

Each BAG is a rosbag2 directory (or a single ``.mcap`` file) written by ``simulate``, ``run_graph``
or the ``recorder``.  Writes into ``--out``: ``metrics.json`` (every metric with its unit, per run,
with the controller, road and parameters), ``metrics.md`` (a table, runs as columns), ``claims.md``
(each claim of the paper's abstract: holds / does not hold / not decided, with the numbers) and the
PNG figures.

Output folder: created if missing.  An existing, non-empty ``--out`` is refused (exit 2) unless
``--force`` is given; ``--force`` overwrites the files this tool writes and leaves anything else in
the folder alone.  A missing bag or a file that is not a bag: one line on stderr, exit 2.  So is a
run that did not complete (states missing, or its ``run_graph`` summary says it failed), unless
``--partial``: then it is analysed as recorded, with a note and a warning line.  Progress
lines go to stderr (``--quiet`` silences them); the claim verdicts are printed on stdout.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from halfcar_ros.analysis.run_checks import (
    degradation,
    incomplete_reason,
    realtime_timing_note,
    road_held_note,
    run_graph_summary,
    run_graph_verdict,
)
from halfcar_ros.cli.common import OneLineParser, UsageError, run_main
from halfcar_ros.core.params import ParamError


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="analyze", description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories (or .mcap files) of runs")
    parser.add_argument("--out", required=True, help="output folder for metrics.json, metrics.md, claims.md, figures")
    parser.add_argument("--force", action="store_true", help="write into an existing non-empty --out")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument(
        "--partial",
        action="store_true",
        help="analyse runs that did not complete (a failed or interrupted run) too, each with a note",
    )
    return parser


def check_out_dir(out: Path, force: bool) -> None:
    """Refuse a file, a non-empty folder unless ``force``, and a place where no folder can be made."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise UsageError(f"--out {out}: folder exists and is not empty; choose another or pass --force to overwrite")
    existing = _nearest_existing(out)
    if not existing.is_dir():
        raise UsageError(f"--out {out}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: {existing} is not writable")


def _nearest_existing(path: Path) -> Path:
    """``path`` itself if it exists, else its nearest existing parent."""
    return next(p for p in (path.absolute(), *path.absolute().parents) if p.exists())


def _staging_dir(out: Path) -> Path | None:
    """A new ``--out`` is written into a hidden sibling first and renamed at the end, so an
    interrupted or failed analysis leaves nothing; an existing one (``--force``) is written in place."""
    if out.exists():
        return None
    try:  # out's missing parents are made at the end
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=_nearest_existing(out.parent)))
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create a folder there ({exc.strerror})") from None
    umask = os.umask(0)
    os.umask(umask)
    staging.chmod(0o777 & ~umask)  # as mkdir would make it, not mkdtemp's 0700
    return staging


def _load_runs(args: argparse.Namespace, say: Any) -> list[Any]:
    """Every BAG as a run (one-line UsageError / BagError otherwise), with distinct names."""
    from halfcar_ros.analysis.fallback import fallback_note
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
        summary = run_graph_summary(bag)  # beside the bag, read once
        verdict = run_graph_verdict(summary)
        run_.notes.extend(f"run_graph warned: {w}" for w in verdict.get("warnings") or [])
        timing = realtime_timing_note(summary)
        if timing is not None:
            run_.notes.append(timing)
        fallback = fallback_note(run_)
        if fallback is not None:
            run_.notes.append(fallback)
        held = road_held_note(run_.params)
        if held is not None and not any(held in note for note in run_.notes):
            run_.notes.append(held)
        run_.degraded = degradation(run_, summary)
        if run_.degraded:
            text = "; ".join(run_.degraded)
            run_.notes.append(f"DEGRADED realtime run, no claim decided on it: {text}")
            print(f"analyze: warning: bag '{bag}': degraded: {text}", file=sys.stderr, flush=True)
        reason = incomplete_reason(run_, verdict)
        if reason is not None:
            if not args.partial:
                raise UsageError(f"bag '{bag}': not a complete run: {reason}; analyse it anyway with --partial")
            run_.notes.append(f"INCOMPLETE RUN, analysed as recorded (--partial): {reason}")
            print(f"analyze: warning: bag '{bag}': not a complete run: {reason}", file=sys.stderr, flush=True)
        runs.append(run_)
    unique_names(runs)
    return runs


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

    staging = _staging_dir(out)
    try:
        runs = _load_runs(args, say)
        doc = analyze_runs(runs, staging or out, figures=not args.no_figures, progress=say)
        if staging is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(staging), str(out))
    except ValueError as exc:  # a topic lacking fields or samples: name it in one line
        raise UsageError(f"analysis failed: {exc}") from None
    finally:
        if staging is not None and staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    claims = doc.get("claims", [])
    if isinstance(claims, list):
        for scenario in claims:
            print(f"scenario: {scenario['scenario']}")
            for claim in scenario["claims"]:
                print(f"  {claim['verdict']:>13s}: {claim['statement']}")
    figures = doc.get("figures")
    n_figures = len(figures) if isinstance(figures, list) else 0
    print(
        f"wrote {out / 'metrics.json'}, {out / 'metrics.md'}, {out / 'claims.md'}"
        + ("" if args.no_figures else f" and {n_figures} figures")
    )
    say("done")
    return 0


def main(argv: list[str] | None = None) -> None:
    """Console entry point: exit 0, or 2 with one line on bad input."""
    run_main(run, argv)


if __name__ == "__main__":
    main()
