"""The batch engine: many closed-loop runs at once, each equal to the scalar core's :func:`simulate`.

    results = simulate_batch([params_1, params_2, ...])     # one RunResult per scenario, in order

Each element may differ in anything: vehicle (and payload step), initial state, road (any type,
CSV included), controller (passive, conventional, composite, skyhook, any regression and gains) and
timing.  What runs where:

* roads: the scalar core's :meth:`~halfcar_ros.core.road_profile.RoadProfile.rows`, per scenario (the very
  rows ``simulate`` feeds its plant);
* plant and controller: the compiled loop of :mod:`halfcar_ros.core.batch_kernel`, one scenario
  after another over the scenario axis, packed from the scalar classes' own constants
  (:class:`~halfcar_ros.core.controllers.Controller`'s gains and known model, the vehicle's inverse
  masses) so that there is one definition of each;
* power: :func:`~halfcar_ros.core.power.power_arrays` over each run's states, as ``simulate`` does.

The scalar core stays the node graph's oracle; this engine is checked against it (every topic of
a random batch to 1e-12 relative, ``test/core/test_batch.py``).  A scenario whose plant diverges
(or whose command is NaN) does not stop the batch: its result has ``status`` set and NaN rows
after the step where it stopped, where the scalar core raises :class:`PlantDivergedError`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from halfcar_ros.core import batch_kernel
from halfcar_ros.core.controllers import Controller
from halfcar_ros.core.params import ALGORITHMS, REGRESSIONS, Params
from halfcar_ros.core.power import power_arrays
from halfcar_ros.core.roads import make_road, rear_delay
from halfcar_ros.core.simulation import RunResult
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, ROAD, STATE, FloatArray

IntArray = npt.NDArray[np.int64]

STATUS_TEXT = {
    batch_kernel.OK: "ok",
    batch_kernel.DIVERGED: "the plant diverged",
    batch_kernel.NAN_COMMAND: "the controller's command was NaN",
}


@dataclass
class BatchRun:
    """One scenario of a batch: its :class:`RunResult` (topics as ``simulate`` makes them) and status."""

    result: RunResult
    status: int  #: batch_kernel.OK, DIVERGED or NAN_COMMAND
    stopped_at: int  #: the step the run stopped at (``sim.steps`` when it ran to the end)

    @property
    def ok(self) -> bool:
        return self.status == batch_kernel.OK


def _vehicle_row(p: Params) -> list[float]:
    v = p.vehicle
    loaded = v.loaded()
    return [
        v.k_f, v.k_r, v.k_nf, v.k_nr, v.c_f, v.c_r, float(v.damper_asymmetric), v.c_f_comp, v.c_r_comp,
        v.k_tf, v.k_tr, v.c_tf, v.c_tr, v.a, v.b, v.u_max,
        1.0 / v.M, 1.0 / v.I, 1.0 / v.m_f, 1.0 / v.m_r, 1.0 / loaded.M, 1.0 / loaded.I,
    ]  # fmt: skip


def _controller_row(p: Params) -> list[float]:
    """The constants :class:`Controller` computes for its hot path, read from a real instance."""
    ctl = Controller(p)
    (k1, k2, k3, k4, h, ih, hg1, hg2, kap1, kap2, lo1, hi1, lo2, hi2, dec, lam) = ctl._gains
    inv_ab = ctl._model[11]
    return [
        float(ALGORITHMS.index(ctl.algorithm)), float(REGRESSIONS.index(ctl.regression)),
        k1, k2, k3, k4, h, ih, hg1, hg2, kap1, kap2, lo1, hi1, lo2, hi2, dec, lam, ctl.T_r,
        ctl._theta_0[0], ctl._theta_0[1], inv_ab, ctl.c_sky,
    ]  # fmt: skip


def pack(params: Sequence[Params]) -> tuple[FloatArray, FloatArray, IntArray, FloatArray, FloatArray]:
    """The kernel's inputs for ``params``: vehicle, controller and integer columns, initial states, road rows."""
    n_max = max(p.sim.steps for p in params)
    veh = np.array([_vehicle_row(p) for p in params], dtype=np.float64)
    ctl = np.array([_controller_row(p) for p in params], dtype=np.float64)
    ints = np.array(
        [(p.sim.steps, min(p.vehicle.payload_step_index(p.sim.dt), 2**62), p.sim.substeps) for p in params],
        dtype=np.int64,
    )
    x0 = np.array([p.initial.as_tuple() for p in params], dtype=np.float64)
    roads = np.zeros((len(params), n_max + 1, ROAD.size), dtype=np.float64)
    made: dict[tuple[object, ...], FloatArray] = {}  # the controllers of one scenario share its road
    for i, p in enumerate(params):
        key = (p.road, rear_delay(p), p.sim.steps, p.sim.dt)
        rows = made.get(key)
        if rows is None:
            rows = made[key] = np.asarray(make_road(p).rows(p.sim.steps + 1, p.sim.dt), dtype=np.float64)
        roads[i, : rows.shape[0]] = rows
    return veh, ctl, ints, x0, roads


def run_batch(params: Sequence[Params]) -> list[BatchRun]:
    """Run every scenario of ``params``; one :class:`BatchRun` each, in order."""
    if not params:
        return []
    veh, ctl, ints, x0, roads = pack(params)
    n_max = int(ints[:, 0].max())
    s = len(params)
    state = np.full((s, n_max + 1, STATE.size), np.nan)
    cs = np.full((s, n_max, CONTROLLER_STATE.size), np.nan)
    cmd = np.full((s, n_max, 2), np.nan)
    status = np.zeros((s, 2), dtype=np.int64)
    started = time.perf_counter()
    batch_kernel.closed_loop(veh, ctl, ints, x0, roads, state, cs, cmd, status)
    wall = (time.perf_counter() - started) / s
    return [_unpack(p, roads[i], state[i], cs[i], cmd[i], status[i], wall) for i, p in enumerate(params)]


def _unpack(
    p: Params, roads: FloatArray, state: FloatArray, cs: FloatArray, cmd: FloatArray, status: IntArray, wall: float
) -> BatchRun:
    n = p.sim.steps
    state_rows = state[: n + 1]
    command_rows = np.empty((n, COMMAND.size))
    command_rows[:, 0] = state_rows[:n, 0]
    command_rows[:, 1] = np.arange(n, dtype=np.float64)
    command_rows[:, 2:] = cmd[:n]
    fields = {name: state_rows[:, i] for i, name in enumerate(STATE.fields)}
    power = power_arrays(fields, p)
    result = RunResult(
        params=p,
        topics={
            ROAD.name: roads[: n + 1],
            STATE.name: state_rows,
            COMMAND.name: command_rows,
            CONTROLLER_STATE.name: cs[:n],
            POWER.name: np.column_stack([power[name] for name in POWER.fields]),
        },
        wall_time_s=wall,
    )
    return BatchRun(result, int(status[0]), int(status[1]))


def simulate_batch(params: Sequence[Params]) -> list[RunResult]:
    """:func:`~halfcar_ros.core.simulation.simulate` for each of ``params`` (a diverged scenario has NaN rows)."""
    return [run.result for run in run_batch(params)]
