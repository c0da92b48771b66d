"""Why the batch engine is compiled: the plant alone, vectorised with numpy over a scenario axis.

    python scripts/bench_batch_numpy.py [--scenarios 1000] [--steps 500]

Times the passive plant's RK4 step (the plant's equations, no controller, no outputs) as numpy
array operations over S scenarios, against the compiled kernel of halfcar_ros.core.batch_kernel
running the whole closed loop (plant, controller, outputs) on the same scenarios, and prints both
as scenario-steps per second.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from halfcar_ros.core import batch, batch_kernel
from halfcar_ros.core.params import defaults
from halfcar_ros.topics import CONTROLLER_STATE, STATE


def numpy_plant(veh: np.ndarray, x: np.ndarray, roads: np.ndarray, h: float, steps: int) -> None:
    kf, kr, cf, cr, ktf, ktr, ctf, ctr, a, b = (veh[:, i] for i in (0, 1, 4, 5, 9, 10, 11, 12, 13, 14))
    iM, iI, imf, imr = (veh[:, i] for i in (16, 17, 18, 19))

    def acc(y: np.ndarray, r: np.ndarray) -> np.ndarray:
        sp, cp = np.sin(y[2]), np.cos(y[2])
        df = y[0] + a * sp - y[4]
        dr = y[0] - b * sp - y[6]
        dfd = y[1] + a * cp * y[3] - y[5]
        drd = y[1] - b * cp * y[3] - y[7]
        gf = kf * df + cf * dfd
        gr = kr * dr + cr * drd
        ftf = ktf * (y[4] - r[0]) + ctf * (y[5] - r[2])
        ftr = ktr * (y[6] - r[1]) + ctr * (y[7] - r[3])
        return np.array([y[1], -(gf + gr) * iM, y[3], (b * gr - a * gf) * cp * iI, y[5], (gf - ftf) * imf,
                         y[7], (gr - ftr) * imr])  # fmt: skip

    for k in range(steps):
        r0 = roads[:, k, 2:6].T
        r1 = roads[:, k, 6:10].T
        rm = 0.5 * (r0 + r1)
        k1 = acc(x, r0)
        k2 = acc(x + 0.5 * h * k1, rm)
        k3 = acc(x + 0.5 * h * k2, rm)
        k4 = acc(x + h * k3, r1)
        x += h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=500)
    args = parser.parse_args()
    s, n = args.scenarios, args.steps
    params = [defaults().with_values(**{"vehicle.M": 900.0 + 0.5 * i, "sim.duration": n / 1000.0}) for i in range(s)]
    veh, ctl, ints, x0, roads = batch.pack(params)
    x = x0.T.copy()
    started = time.perf_counter()
    numpy_plant(veh, x, roads, 1e-3, n)
    numpy_rate = s * n / (time.perf_counter() - started)
    state = np.empty((s, n + 1, STATE.size))
    cs = np.empty((s, n, CONTROLLER_STATE.size))
    cmd = np.empty((s, n, 2))
    status = np.zeros((s, 2), dtype=np.int64)
    batch_kernel.closed_loop(veh[:1], ctl[:1], ints[:1], x0[:1], roads[:1], state[:1], cs[:1], cmd[:1], status[:1])
    best = float("inf")
    for _ in range(2):  # the second pass writes into memory already mapped, as the numpy loop's x is
        started = time.perf_counter()
        batch_kernel.closed_loop(veh, ctl, ints, x0, roads, state, cs, cmd, status)
        best = min(best, time.perf_counter() - started)
    compiled_rate = s * n / best
    print(f"numpy, plant only, vectorised over {s} scenarios: {numpy_rate:.3g} scenario-steps/s")
    print(f"compiled closed loop (plant + controller + outputs):  {compiled_rate:.3g} scenario-steps/s")
    print(f"compiled / numpy: {compiled_rate / numpy_rate:.1f}x")


if __name__ == "__main__":
    main()
