"""Where a lockstep step's time goes: the hops of the critical path, beside a ping-pong of the same run.

    python scripts/hop_trace.py [--duration 5] [--composed] [--out DIR]

Runs the two-process EventsExecutor ping-pong of ``make bench``, then a lockstep ``run_graph``
(without the recorder, as the bench's goal runs) with ``HALFCAR_HOP_TRACE`` set
(:mod:`halfcar_ros.nodes.hop_trace`), and prints a markdown table: the median and p90 of each
stretch between two points over the middle of the run, and what they add up to against the step.
Run it after ``make build``, with the package's environment sourced.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from halfcar_ros.bench.ping_pong import ping_pong
from halfcar_ros.graph.processes import package_lib_dir
from halfcar_ros.nodes import hop_trace

CONFIG = Path(__file__).resolve().parents[1] / "config" / "halfcar.yaml"
DOMAIN = 91
#: (stretch, from point, to point, the step of the "to" point relative to k)
STRETCHES: tuple[tuple[str, str, str, int], ...] = (
    ("plant: state publish call", "plant_state_publish", "plant_state_published", 0),
    ("state publish -> controller wakes", "plant_state_publish", "controller_woke", 0),
    ("controller: take, decode, check the state", "controller_woke", "controller_state_taken", 0),
    ("controller: the law", "controller_state_taken", "controller_command_publish", 0),
    ("command publish -> plant wakes", "controller_command_publish", "plant_woke", 0),
    ("plant: take and accept the command", "plant_woke", "plant_command_taken", 0),
    ("plant: integrate the step", "plant_command_taken", "plant_advanced", 0),
    ("plant: to the next state's publish", "plant_advanced", "plant_state_publish", 1),
)
#: the chain above, end to end: one step
STEP = ("step (state k publish -> state k+1 publish)", "plant_state_publish", "plant_state_publish", 1)


def stretch_us(stamps: dict[str, np.ndarray], a: str, b: str, shift: int, first: int, last: int) -> np.ndarray:
    """Microseconds from point ``a`` at step k to point ``b`` at step k + ``shift``, for the k in
    [first, last) that passed both (a loop that found its input in the pass before did not wake for it)."""
    k = np.arange(first, last)
    start, end = stamps[a][k], stamps[b][k + shift]
    both = (start > 0) & (end > 0)
    return (end[both] - start[both]).astype(np.float64) / 1e3


def table(stamps: dict[str, np.ndarray], steps: int, ping_pong_us: float) -> str:
    first, last = steps // 5, steps - steps // 5  # the middle of the run: no start-up, no end
    lines = ["| stretch | median us | p90 us |", "|---|---:|---:|"]
    medians = {}
    for name, a, b, shift in (*STRETCHES, STEP):
        values = stretch_us(stamps, a, b, shift, first, last)
        medians[name] = float(np.median(values))
        lines.append(f"| {name} | {medians[name]:.1f} | {np.percentile(values, 90):.1f} |")
    # the chain is STRETCHES[1:]: the publish call (the first) is inside the hop that follows it
    total = sum(medians[name] for name, *_ in STRETCHES[1:])
    lines.append(f"| the stretches' medians added up | {total:.1f} | |")
    lines.append(f"| ping-pong round trip right before (median) | {ping_pong_us:.1f} | |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--composed", action="store_true")
    parser.add_argument("--out", type=Path, default=None, help="keep the traces here (default: a temporary folder)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.out or Path(tmp) / "trace"
        baseline = ping_pong("events", True, DOMAIN + 1, 2000)["median_us"]
        env = {**os.environ, hop_trace.ENV: str(folder)}
        command = [
            str(package_lib_dir() / "run_graph"), "--params", str(CONFIG), "--mode", "lockstep",
            "--duration", str(args.duration), "--no-record", "--quiet", "--domain-id", str(DOMAIN),
            "--out", str(Path(tmp) / "run"), *(["--composed"] if args.composed else []),
        ]  # fmt: skip
        result = subprocess.run(command, env=env, capture_output=True, text=True)
        if result.returncode != 0:
            print(f"hop_trace: run_graph failed: {result.stderr.strip()[-1000:]}", file=sys.stderr)
            return 1
        summary = json.loads((Path(tmp) / "run" / "summary.json").read_text())
        plant = summary["nodes"]["plant_simulator"]
        print(f"lockstep {'composed' if args.composed else 'separate processes'}, {args.duration:g} s: "
              f"step_time_us {float(plant['step_time_us']):.1f}")  # fmt: skip
        print(table(hop_trace.load(folder), int(plant["steps"]), baseline))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
