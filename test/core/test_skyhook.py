"""Skyhook (MODEL.md section 6a) as a built-in law, against the textbook force worked out by hand.

The reference: the ideal skyhook damper of Karnopp et al. (1974) per corner, u = -c_sky v, with v
the vertical velocity of the body over the axle, z_c_dot + a cos(phi) phi_dot in front and
z_c_dot - b cos(phi) phi_dot at the rear.  The numbers below are that arithmetic done by hand
(cos 0.05 = 0.998750260395, cos 0.02 = 0.999800006667), not the controller's code.
"""

from __future__ import annotations

import numpy as np
import pytest

from halfcar_ros.core.controllers import make_controller
from halfcar_ros.core.metrics import rms
from halfcar_ros.core.params import defaults
from halfcar_ros.core.simulation import simulate
from halfcar_ros.topics import CONTROLLER_STATE, STATE

CS = CONTROLLER_STATE.index


def _row(**fields: float) -> list[float]:
    row = [0.0] * STATE.size
    for name, value in fields.items():
        row[STATE.index(name)] = value
    return row


@pytest.mark.parametrize(
    ("c_sky", "fields", "expected"),
    [
        # v_f = 0.1 + 1.6 (0.998750260395)(0.2) = 0.419600083326, v_r = 0.1 - 1.7 (0.998750260395)(0.2)
        # = -0.239575088534; u = -3000 v
        (3000.0, {"z_c_dot": 0.1, "phi": 0.05, "phi_dot": 0.2}, (-1258.800249979, 718.725265603)),
        # v_f = -0.3 + 1.6 (0.999800006667)(-0.5) = -1.099840005333, v_r = -0.3 - 1.7 (0.999800006667)(-0.5)
        # = 0.549830005667; u = -2000 v
        (2000.0, {"z_c_dot": -0.3, "phi": -0.02, "phi_dot": -0.5}, (2199.680010667, -1099.660011333)),
        # at rest, displaced: no velocity, no force (skyhook is a damper, not a spring)
        (3000.0, {"z_c": 0.05, "phi": 0.03, "d_f": 0.04, "d_r": -0.02}, (0.0, 0.0)),
    ],
)
def test_skyhook_force_is_the_textbook_force(
    c_sky: float, fields: dict[str, float], expected: tuple[float, float]
) -> None:
    params = defaults().with_values(**{"controller.algorithm": "skyhook", "controller.c_sky": c_sky})
    u_f, u_r, cs = make_controller(params).step_values(_row(**fields))
    assert (u_f, u_r) == pytest.approx(expected, rel=1e-9, abs=1e-9)
    v = params.vehicle
    assert cs[CS("u_1")] == pytest.approx(u_f + u_r, rel=1e-12, abs=1e-9)
    assert cs[CS("u_2")] == pytest.approx(v.a * u_f - v.b * u_r, rel=1e-12, abs=1e-9)
    assert cs[CS("saturated")] == 0.0


def test_skyhook_saturates_at_u_max_and_says_so() -> None:
    params = defaults().with_values(**{"controller.algorithm": "skyhook", "vehicle.u_max": 1000.0})
    # v_f = 2.0 + 1.6 (1)(0.1) = 2.16 -> -6480 N; v_r = 2.0 - 1.7 (1)(0.1) = 1.83 -> -5490 N: both at -1000 N
    u_f, u_r, cs = make_controller(params).step_values(_row(z_c_dot=2.0, phi_dot=0.1))
    assert (u_f, u_r) == (-1000.0, -1000.0)
    assert cs[CS("saturated")] == 1.0


def test_skyhook_knows_no_mass_and_estimates_nothing() -> None:
    """Neither the initial estimates nor T_r change the force; the estimates stay the initial ones."""
    row = _row(z_c_dot=0.2, phi=0.01, phi_dot=-0.3, u_f=500.0, u_r=-200.0, z_c_ddot=3.0)
    base = defaults().with_values(**{"controller.algorithm": "skyhook"})
    other = base.with_values(**{"controller.M_hat_0": 1400.0, "controller.I_hat_0": 700.0, "controller.T_r": 0.5})
    ctl = make_controller(base)
    first = ctl.step_values(row)
    second = ctl.step_values(row)
    assert first[:2] == second[:2] == make_controller(other).step_values(row)[:2]
    assert second[2][CS("M_hat")] == pytest.approx(base.controller.M_hat_0, rel=1e-12)
    assert second[2][CS("I_hat")] == pytest.approx(base.controller.I_hat_0, rel=1e-12)


def test_skyhook_only_ever_takes_energy_from_the_bodys_absolute_motion() -> None:
    """u_f v_f + u_r v_r <= 0 for any state: the sky damper dissipates (checked on random states)."""
    rng = np.random.default_rng(6)
    params = defaults().with_values(**{"controller.algorithm": "skyhook"})
    a, b = params.vehicle.a, params.vehicle.b
    ctl = make_controller(params)
    for _ in range(200):
        zcd, ph, phd = rng.normal(0.0, 0.5), rng.normal(0.0, 0.05), rng.normal(0.0, 1.0)
        u_f, u_r, _ = ctl.step_values(_row(z_c_dot=zcd, phi=ph, phi_dot=phd))
        v_f, v_r = zcd + a * np.cos(ph) * phd, zcd - b * np.cos(ph) * phd
        assert u_f * v_f + u_r * v_r <= 1e-12


def test_skyhook_calms_the_body_after_a_bump_more_than_the_passive_suspension() -> None:
    """Closed loop on the bump (low-frequency excitation, where skyhook acts): the body's RMS heave
    rate and pitch rate are lower than passive's by more than 10 %."""
    bump = {"road.type": "bump", "sim.duration": 3.0}
    passive = simulate(defaults().with_values(**{**bump, "controller.algorithm": "passive"}))
    skyhook = simulate(defaults().with_values(**{**bump, "controller.algorithm": "skyhook"}))
    for name in ("z_c_dot", "phi_dot"):
        column = STATE.index(name)
        assert rms(skyhook.topics[STATE.name][:, column]) < 0.9 * rms(passive.topics[STATE.name][:, column])
