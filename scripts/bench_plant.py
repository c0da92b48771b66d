#!/usr/bin/env python3
"""Cost of the plant and the road per step [µs] (a benchmark, not a test).

    .venv/bin/python scripts/bench_plant.py [--steps N] [--params config/halfcar.yaml]

Prints, for the parameters' vehicle at ``sim.rate_hz``: the bare RK4 step (inlined, floats only),
``PlantRunner.advance`` (with the numpy command and road row at the API edge),
``PlantRunner.state_row``, ``RoadProfile.row`` for the configured road and for ISO 8608, and the
plant's whole share of a closed-loop step (``road.row + state_row + advance``) as a multiple of
real time.  Best of 3 repetitions (the machine is shared).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from halfcar_ros.core.params import Params, defaults, load_params
from halfcar_ros.core.plant import PlantRunner
from halfcar_ros.core.roads import make_road


def best_of(fn: Callable[[], None], steps: int, repeat: int = 3) -> float:
    """Best wall time per step over ``repeat`` runs of ``fn`` (which does ``steps`` steps) [µs]."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / steps * 1e6


def bench(p: Params, steps: int) -> dict[str, float]:
    dt = p.sim.dt
    road = make_road(p)
    rows = road.rows(steps, dt)
    out: dict[str, float] = {}

    def bare() -> None:
        run = PlantRunner(p)
        step = run._step  # the inlined RK4 itself
        x = run._x
        rl = [r.tolist() for r in rows[:1000]]
        for k in range(steps):
            x = step(x, 100.0, -50.0, rl[k % 1000])

    def advance() -> None:
        run = PlantRunner(p)
        u = np.array([100.0, -50.0])
        for k in range(steps):
            run.advance(u, rows[k])

    def state_row() -> None:
        run = PlantRunner(p)
        for k in range(steps):
            run.state_row(rows[k])

    def plant_loop() -> None:
        rd = make_road(p)
        run = PlantRunner(p)
        u = np.array([100.0, -50.0])
        for k in range(steps):
            r = rd.row(k, dt)
            run.state_row(r)
            run.advance(u, r)

    def road_rows() -> None:
        rd = make_road(p)
        for k in range(steps):
            rd.row(k, dt)

    iso = p.with_values(**{"road.type": "iso8608"})

    def iso_rows() -> None:
        rd = make_road(iso)
        for k in range(steps):
            rd.row(k, dt)

    out["RK4 step (bare)"] = best_of(bare, steps)
    out["PlantRunner.advance"] = best_of(advance, steps)
    out["PlantRunner.state_row"] = best_of(state_row, steps)
    out[f"road.row ({p.road.type})"] = best_of(road_rows, steps)
    out["road.row (iso8608, 400 sinusoids)"] = best_of(iso_rows, steps)
    out["plant share of a loop step (row + state_row + advance)"] = best_of(plant_loop, steps)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--params", type=Path, default=None)
    args = ap.parse_args(argv)
    p = load_params(args.params) if args.params else defaults()
    print(f"plant benchmark: {args.steps} steps at {p.sim.rate_hz:g} Hz, {p.sim.substeps} RK4 substep(s)")
    results = bench(p, args.steps)
    for name, us in results.items():
        print(f"  {name:58s} {us:7.2f} µs/step")
    share = results["plant share of a loop step (row + state_row + advance)"]
    print(f"  plant alone runs at {1e6 / p.sim.rate_hz / share:.0f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
