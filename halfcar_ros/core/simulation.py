"""Offline closed loop: the reference ("oracle") run of the node graph, in one loop without ROS.

The loop order is the graph's lockstep order, step for step, so a lockstep run of the nodes
reproduces this run to round-off::

    for k in 0..N:
        road_row  = road.row(k)                  # road over [t_k, t_(k+1)]   (road_profile)
        state_row = plant.state_row(road_row)    # state at t_k               (plant_simulator)
        power_row = monitor.update(state_row)    # (power_monitor; offline: vectorised after the loop)
        if k == N: stop
        u, cs_row = controller.step(state_row)   # command for step k         (controller)
        plant.advance(u, road_row)               # integrate [t_k, t_(k+1)]   (plant_simulator)

A run therefore has N + 1 road, state, power and clock samples (t_0 .. t_N) and N command and
controller-state samples (t_0 .. t_(N-1)), with N = ``sim.steps``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from halfcar_ros.core.controllers import make_controller
from halfcar_ros.core.params import Params
from halfcar_ros.core.plant import PlantRunner
from halfcar_ros.core.power import power_arrays
from halfcar_ros.core.roads import make_road
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, LAYOUTS, POWER, ROAD, STATE, FloatArray

#: Called as ``progress(k, N)`` about every ``progress_every`` steps.
ProgressCallback = Callable[[int, int], None]


@dataclass
class RunResult:
    """An offline run: the rows of every topic, keyed by topic name, in the layouts of ``topics``."""

    params: Params
    topics: dict[str, FloatArray]
    wall_time_s: float
    extra: dict[str, float] = field(default_factory=dict)

    def field(self, topic: str, name: str) -> FloatArray:
        """One field of one topic as a 1-D array, e.g. ``run.field("/halfcar/state", "z_c")``."""
        return self.topics[topic][:, LAYOUTS[topic].index(name)]

    def as_fields(self) -> dict[str, dict[str, FloatArray]]:
        """Every topic as ``{field name: 1-D array}``, the form the bag loader returns."""
        return {
            topic: {name: rows[:, i] for i, name in enumerate(LAYOUTS[topic].fields)}
            for topic, rows in self.topics.items()
        }

    @property
    def realtime_factor(self) -> float:
        """Simulated time divided by wall time."""
        return self.params.sim.duration / self.wall_time_s if self.wall_time_s > 0 else float("inf")


def simulate(params: Params, progress: ProgressCallback | None = None, progress_every: int = 500) -> RunResult:
    """Run the closed loop of ``params`` (``controller.algorithm`` selects the law) for ``sim.steps`` steps."""
    n_steps = params.sim.steps
    dt = params.sim.dt
    road = make_road(params)
    plant = PlantRunner(params)
    controller = make_controller(params)

    road_rows = np.asarray(road.rows(n_steps + 1, dt), dtype=np.float64)
    if road_rows.shape != (n_steps + 1, ROAD.size):
        raise ValueError(f"road rows have shape {road_rows.shape}, expected {(n_steps + 1, ROAD.size)}")
    road_values = road_rows.tolist()
    # The hot loop runs on plain Python floats (the *_values methods); arrays are built once at the end.
    state_values: list[tuple[float, ...]] = []
    command_values: list[tuple[float, float, float, float]] = []
    cs_values: list[tuple[float, ...]] = []
    state_of = plant.state_values
    advance = plant.advance_values
    control = controller.step_values

    started = time.perf_counter()
    for k in range(n_steps + 1):
        road_row = road_values[k]
        state_row = state_of(road_row)
        state_values.append(state_row)
        if k == n_steps:
            break
        u_f, u_r, cs_row = control(state_row)
        command_values.append((state_row[0], float(k), u_f, u_r))
        cs_values.append(cs_row)
        advance(u_f, u_r, road_row)
        if progress is not None and k % progress_every == 0:
            progress(k, n_steps)
    wall = time.perf_counter() - started
    if progress is not None:
        progress(n_steps, n_steps)
    state_rows = np.array(state_values, dtype=np.float64).reshape(-1, STATE.size)
    # The power monitor is causal and has no effect on the loop, so it runs once over the whole
    # state history: power_arrays is PowerMonitor.update's formulas vectorised (equal to round-off).
    state_fields = {name: state_rows[:, i] for i, name in enumerate(STATE.fields)}
    power_fields = power_arrays(state_fields, params)
    power_rows = np.column_stack([power_fields[name] for name in POWER.fields])
    command_rows = np.array(command_values, dtype=np.float64).reshape(-1, COMMAND.size)
    cs_rows = np.array(cs_values, dtype=np.float64).reshape(-1, CONTROLLER_STATE.size)
    return RunResult(
        params=params,
        topics={
            ROAD.name: road_rows,
            STATE.name: state_rows,
            COMMAND.name: command_rows,
            CONTROLLER_STATE.name: cs_rows,
            POWER.name: power_rows,
        },
        wall_time_s=wall,
    )
