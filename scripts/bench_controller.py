"""Time the controller step (µs per call) on the seed scenario's state rows, and the closed loop.

Usage: ``.venv/bin/python scripts/bench_controller.py [--params config/halfcar.yaml] [--repeat 5]``

The state rows come from one offline composite run (so the inputs are realistic); every law and
regression form then replays them, best of ``--repeat`` passes.  Also prints the offline closed
loop's speed (``core.simulation.simulate``, composite) as a multiple of real time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

from halfcar_ros.core.controllers import make_controller  # noqa: E402
from halfcar_ros.core.params import load_params  # noqa: E402
from halfcar_ros.core.simulation import simulate  # noqa: E402
from halfcar_ros.topics import STATE  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", default=str(ROOT / "config" / "halfcar.yaml"))
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    params = load_params(args.params)
    run = simulate(params.with_values(**{"controller.algorithm": "composite"}))
    rows = list(run.topics[STATE.name][:-1])
    print(f"controller step on {len(rows)} seed-scenario state rows (best of {args.repeat}):")
    for algorithm, regression in (
        ("passive", "increment"),
        ("conventional", "increment"),
        ("composite", "increment"),
        ("composite", "filtered"),
        ("composite", "accelerometer"),
    ):
        ctl = make_controller(
            params.with_values(**{"controller.algorithm": algorithm, "controller.regression": regression})
        )
        step = ctl.step
        best = float("inf")
        for _ in range(args.repeat):
            ctl.reset()
            started = time.perf_counter()
            for row in rows:
                step(row)
            best = min(best, time.perf_counter() - started)
        label = algorithm if algorithm != "composite" else f"composite/{regression}"
        print(f"  {label:26s} {best / len(rows) * 1e6:6.2f} us/step")
    loops = [simulate(params.with_values(**{"controller.algorithm": "composite"})) for _ in range(args.repeat)]
    best_loop = max(loops, key=lambda r: r.realtime_factor)
    print(
        f"offline closed loop (composite, plant + controller + power, {params.sim.rate_hz:g} Hz): "
        f"{best_loop.wall_time_s / params.sim.steps * 1e6:.1f} us/step = {best_loop.realtime_factor:.1f}x real time"
    )


if __name__ == "__main__":
    main()
