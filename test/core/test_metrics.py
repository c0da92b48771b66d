"""Ride and energy metrics (MODEL.md sections 3, 9) against analytic cases and an independent integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from halfcar_ros.core.metrics import (
    energy_balance,
    jerk_rms,
    peak,
    rms,
    settling_time,
    stored_energy,
    weighted_rms,
    wk_magnitude,
)
from halfcar_ros.core.params import defaults

FS = 1000.0


@pytest.mark.parametrize(("f", "expected"), [(1.0, 0.48), (4.0, 0.97), (6.3, 1.05)])
def test_wk_magnitude_matches_model_section_9(f: float, expected: float) -> None:
    assert float(wk_magnitude(f)) == pytest.approx(expected, rel=0.02)


def test_wk_magnitude_matches_iso_2631_table_values() -> None:
    # ISO 2631-1:1997 Table 3, W_k (factor x 1000) at the one-third-octave centre frequencies
    table = {0.5: 418, 1.0: 482, 2.0: 531, 4.0: 967, 6.3: 1054, 8.0: 1036, 16.0: 768, 31.5: 405, 80.0: 132}
    for f, w in table.items():
        assert float(wk_magnitude(f)) == pytest.approx(w / 1000, abs=0.002), f


@pytest.mark.parametrize("f", [1.0, 4.0, 6.3, 20.0])
def test_weighted_rms_of_a_sine_is_wk_times_rms(f: float) -> None:
    A = 0.7
    t = np.arange(0.0, 40.0, 1.0 / FS)  # whole periods of every f above
    x = A * np.sin(2 * np.pi * f * t)
    expected = float(wk_magnitude(f)) * A / math.sqrt(2)
    assert weighted_rms(x, FS, "fft") == pytest.approx(expected, rel=1e-9)
    # causal filter from rest: the start-up transient costs a little over 40 s
    assert weighted_rms(x, FS, "iir") == pytest.approx(expected, rel=0.005)


def test_weighted_rms_rejects_unknown_method_and_too_low_rate() -> None:
    with pytest.raises(ValueError, match="method"):
        weighted_rms(np.zeros(10), FS, "bogus")
    with pytest.raises(ValueError, match="too low"):
        weighted_rms(np.zeros(10), 10.0)


def test_rms_and_peak_of_a_known_sine() -> None:
    A = 2.5
    t = np.arange(0.0, 2.0, 1.0 / FS)
    x = A * np.sin(2 * np.pi * 5.0 * t + 0.3)
    assert rms(x) == pytest.approx(A / math.sqrt(2), rel=1e-12)
    assert peak(x) == pytest.approx(A, rel=2e-4)  # the sampled maximum, within (2 pi f / fs)^2 / 8
    assert peak(-x) == peak(x)
    assert math.isnan(rms(np.empty(0))) and math.isnan(peak(np.empty(0)))
    # jerk of a * sin(w t) has RMS a w / sqrt(2)
    assert jerk_rms(t, x) == pytest.approx(A * 2 * np.pi * 5.0 / math.sqrt(2), rel=1e-3)


def test_settling_time_of_an_exponential_decay() -> None:
    tau = 0.4
    t = np.arange(0.0, 5.0, 1.0 / FS)
    q = 0.02 * np.exp(-t / tau)
    assert settling_time(t, q) == pytest.approx(tau * math.log(50.0), abs=1.5 / FS)
    assert settling_time(t, q, rel=0.0, abs_band=0.02 * math.exp(-1.0)) == pytest.approx(tau, abs=1.5 / FS)
    assert math.isnan(settling_time(t, 0.02 * np.cos(2 * np.pi * t)))  # never settles
    assert settling_time(t, np.zeros_like(t)) == 0.0


def _model_rhs(vehicle, u_f: float, u_r: float, road):
    """MODEL.md section 3 written out here, independently of the plant module."""
    v = vehicle

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        zc, vz, ph, vp, zf, vf, zr, vr = x
        rf, rr, vrf, vrr = road(t)
        df = zc + v.a * math.sin(ph) - zf
        dr = zc - v.b * math.sin(ph) - zr
        dfd = vz + v.a * math.cos(ph) * vp - vf
        drd = vz - v.b * math.cos(ph) * vp - vr
        Ff = v.k_f * df + v.k_nf * df**3 + v.c_f * dfd
        Fr = v.k_r * dr + v.k_nr * dr**3 + v.c_r * drd
        Ftf = v.k_tf * (zf - rf) + v.c_tf * (vf - vrf)
        Ftr = v.k_tr * (zr - rr) + v.c_tr * (vr - vrr)
        return np.array(
            [
                vz,
                (-Ff - Fr + u_f + u_r) / v.M,
                vp,
                (v.a * math.cos(ph) * (u_f - Ff) - v.b * math.cos(ph) * (u_r - Fr)) / v.I,
                vf,
                (Ff - u_f - Ftf) / v.m_f,
                vr,
                (Fr - u_r - Ftr) / v.m_r,
            ]
        )

    return rhs


def _sampled_run(h: float) -> tuple[dict[str, np.ndarray], float]:
    p = defaults().with_values(**{"vehicle.k_nf": 2.0e6, "vehicle.k_nr": 1.0e6})
    v = p.vehicle
    A, w, delay = 0.02, 2 * np.pi * 1.5, (v.a + v.b) / 20.0

    def road(t):
        return (A * np.sin(w * t), A * np.sin(w * (t - delay)), A * w * np.cos(w * t), A * w * np.cos(w * (t - delay)))

    u_f, u_r = 800.0, -500.0
    x0 = [0.02, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0]
    t = np.arange(0.0, 3.0 + h / 2, h)
    sol = solve_ivp(_model_rhs(v, u_f, u_r, road), (0.0, 3.0), x0, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=t)
    zc, vz, ph, vp, zf, vf, zr, vr = sol.y
    rf, rr, vrf, vrr = road(t)
    state = {
        "t": t,
        "k": np.arange(t.size, dtype=float),
        "z_c": zc,
        "z_c_dot": vz,
        "phi": ph,
        "phi_dot": vp,
        "z_f": zf,
        "z_f_dot": vf,
        "z_r": zr,
        "z_r_dot": vr,
        "d_f": zc + v.a * np.sin(ph) - zf,
        "d_r": zc - v.b * np.sin(ph) - zr,
        "d_f_dot": vz + v.a * np.cos(ph) * vp - vf,
        "d_r_dot": vz - v.b * np.cos(ph) * vp - vr,
        "u_f": np.full(t.size, u_f),
        "u_r": np.full(t.size, u_r),
        "z_rf": rf,
        "z_rr": rr,
        "z_rf_dot": vrf,
        "z_rr_dot": vrr,
    }
    return state, v


def test_energy_balance_closes_on_an_independent_solution_and_converges_second_order() -> None:
    s1, v = _sampled_run(2e-3)
    s2, _ = _sampled_run(1e-3)
    b1 = energy_balance(s1, v)
    b2 = energy_balance(s2, v)
    r1 = abs(b1["residual"][-1]) / b1["W_gross"][-1]
    r2 = abs(b2["residual"][-1]) / b2["W_gross"][-1]
    assert r2 < 1e-5, r2
    assert r1 / r2 > 3.5, (r1, r2)  # trapezoid on samples: second order
    # the terms have their physical signs: dampers dissipate, the actuators here do work both ways
    assert b2["W_damp"][-1] > 0 and b2["W_tyre_damp"][-1] > 0
    assert np.all(np.diff(b2["W_damp"]) >= 0)


def test_stored_energy_agrees_with_the_plant() -> None:
    from halfcar_ros.core.plant import HalfCarPlant

    s, v = _sampled_run(5e-2)
    plant = HalfCarPlant(v)
    E = stored_energy(s, v)
    for i in range(0, s["t"].size, 7):
        x = [s[n][i] for n in ("z_c", "z_c_dot", "phi", "phi_dot", "z_f", "z_f_dot", "z_r", "z_r_dot")]
        road4 = [s[n][i] for n in ("z_rf", "z_rr", "z_rf_dot", "z_rr_dot")]
        assert E[i] == pytest.approx(plant.energy(x, road4), rel=1e-12, abs=1e-12)
