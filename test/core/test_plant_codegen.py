"""The generated plant code: the inlined RK4 step is classical RK4 of the generated accelerations on the
Hermite road, for one substep and several; the state row's travel and forces are HalfCarPlant's.

The equations themselves are checked against independent references in test_plant.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from halfcar_ros.core.params import VehicleParams, defaults
from halfcar_ros.core.plant import HalfCarPlant
from halfcar_ros.core.plant_codegen import make_accelerations, make_row_values, make_stepper
from halfcar_ros.core.road_hermite import hermite_road

NONLINEAR = {
    "vehicle.k_nf": 2.0e6,
    "vehicle.k_nr": 3.0e6,
    "vehicle.damper_asymmetric": True,
    "vehicle.c_f_comp": 700.0,
    "vehicle.c_r_comp": 900.0,
}
STATE = (0.01, -0.2, 0.03, 0.4, -0.005, 0.3, 0.008, -0.6)
ROW = (0.25, 250.0, 0.002, -0.001, 0.05, -0.04, 0.0021, -0.0011, 0.07, -0.02)  # t, k, road at t_k and t_(k+1)


def vehicle(nonlinear: bool) -> VehicleParams:
    return (defaults().with_values(**NONLINEAR) if nonlinear else defaults()).vehicle  # type: ignore[arg-type]


def plain_rk4(v: VehicleParams, x: tuple[float, ...], u: tuple[float, float], h: float, n: int) -> np.ndarray:
    """n classical RK4 substeps of the generated accelerations, the road from hermite_road at each stage time."""
    acc = make_accelerations(v)

    def f(s: float, y: np.ndarray) -> np.ndarray:
        a = acc(*y.tolist(), *u, *hermite_road(ROW, s, h))
        return np.array([y[1], a[0], y[3], a[1], y[5], a[2], y[7], a[3]])

    y = np.array(x)
    dt = h / n
    for j in range(n):
        s0, sm, s1 = j / n, (j + 0.5) / n, (j + 1) / n
        k1 = f(s0, y)
        k2 = f(sm, y + dt / 2 * k1)
        k3 = f(sm, y + dt / 2 * k2)
        k4 = f(s1, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


@pytest.mark.parametrize("nonlinear", [False, True])
@pytest.mark.parametrize("substeps", [1, 3])
def test_the_inlined_step_is_classical_rk4_on_the_hermite_road(nonlinear: bool, substeps: int) -> None:
    v = vehicle(nonlinear)
    h = 1e-3
    step = make_stepper(v, h, substeps)
    got = np.array(step(STATE, 300.0, -200.0, ROW))
    np.testing.assert_allclose(got, plain_rk4(v, STATE, (300.0, -200.0), h, substeps), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("nonlinear", [False, True])
def test_the_state_row_carries_the_plants_travel_forces_and_accelerations(nonlinear: bool) -> None:
    v = vehicle(nonlinear)
    plant = HalfCarPlant(v)
    row = make_row_values(v)(STATE, 300.0, -200.0, ROW, 250, 1e-3, 0.002, 1.0)
    road4 = ROW[2:6]
    assert row[:2] == (0.25, 250.0) and row[2:10] == STATE
    np.testing.assert_allclose(row[10:14], plant.travel(STATE), rtol=1e-14, atol=1e-18)
    deriv = plant.derivatives(STATE, 300.0, -200.0, road4)
    np.testing.assert_allclose(row[14:16], deriv[[1, 3]], rtol=1e-14)
    np.testing.assert_allclose(row[16:18], plant.tyre_forces(STATE, road4), rtol=1e-14)
    assert row[18:] == (300.0, -200.0, *road4, 0.002, 1.0)
