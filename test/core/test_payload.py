"""The payload step (MODEL.md section 3a) against an independent reference and its energy bookkeeping.

Reference: the equations of motion written out here with numpy (not the plant's generated code),
integrated by scipy's DOP853 in pieces: before the step with ``M, I``, after it with ``M + dM``,
``I + dI``, the state carried across unchanged, and restarts at every kink of the bump road.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import fields

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from halfcar_ros.core.metrics import energy_balance, run_metrics
from halfcar_ros.core.params import ControllerParams, ParamError, Params, VehicleParams, defaults
from halfcar_ros.core.plant import PlantRunner
from halfcar_ros.core.roads import make_road
from halfcar_ros.core.simulation import simulate
from halfcar_ros.topics import STATE

PAYLOAD = {"vehicle.payload_t": 1.2, "vehicle.payload_dM": 350.0, "vehicle.payload_dI": 120.0}


def _accelerations(
    v: VehicleParams, M: float, I: float, x: np.ndarray, u: tuple[float, float], road4: tuple[float, ...]
) -> np.ndarray:
    zc, vz, ph, vp, zf, vf, zr, vr = x
    d_f = zc + v.a * math.sin(ph) - zf
    d_r = zc - v.b * math.sin(ph) - zr
    dd_f = vz + v.a * math.cos(ph) * vp - vf
    dd_r = vz - v.b * math.cos(ph) * vp - vr
    G_f = v.k_f * d_f + v.c_f * dd_f - u[0]  # net suspension force on the wheel (tension positive)
    G_r = v.k_r * d_r + v.c_r * dd_r - u[1]
    F_tf = v.k_tf * (zf - road4[0]) + v.c_tf * (vf - road4[2])
    F_tr = v.k_tr * (zr - road4[1]) + v.c_tr * (vr - road4[3])
    return np.array([
        vz, -(G_f + G_r) / M, vp, math.cos(ph) * (v.b * G_r - v.a * G_f) / I,
        vf, (G_f - F_tf) / v.m_f, vr, (G_r - F_tr) / v.m_r,
    ])  # fmt: skip


def _bump(p: Params) -> tuple[list[float], object]:
    r = p.road
    tau = (p.vehicle.a + p.vehicle.b) / r.speed
    w = 2.0 * math.pi * r.speed / r.bump_length
    dur = r.bump_length / r.speed

    def one(t: float) -> tuple[float, float]:
        s = t - r.bump_start
        if 0.0 <= s <= dur:
            return 0.5 * r.bump_height * (1.0 - math.cos(w * s)), 0.5 * r.bump_height * w * math.sin(w * s)
        return 0.0, 0.0

    def road(t: float) -> tuple[float, float, float, float]:
        zf, vf = one(t)
        zr, vr = one(t - tau)
        return zf, zr, vf, vr

    kinks = [r.bump_start, r.bump_start + dur, r.bump_start + tau, r.bump_start + dur + tau]
    return kinks, road


def _reference(p: Params, u: tuple[float, float], t_eval: np.ndarray) -> np.ndarray:
    v = p.vehicle
    kinks, road = _bump(p)
    t_p = v.payload_step_index(p.sim.dt) * p.sim.dt
    T = float(t_eval[-1])
    breaks = sorted({0.0, T, t_p, *(b for b in kinks if 0.0 < b < T)})
    x = np.array(p.initial.as_tuple())
    out = np.empty((t_eval.size, 8))
    out[0] = x
    for t_a, t_b in itertools.pairwise(breaks):
        M, I = (v.M + v.payload_dM, v.I + v.payload_dI) if t_a >= t_p - 1e-12 else (v.M, v.I)
        sel = (t_eval > t_a + 1e-12) & (t_eval <= t_b + 1e-12)
        sol = solve_ivp(
            lambda t, y, M=M, I=I: _accelerations(v, M, I, y, u, road(t)),  # type: ignore[misc]
            (t_a, t_b), x, method="DOP853", rtol=1e-11, atol=1e-14,
            t_eval=np.clip(t_eval[sel], t_a, t_b), dense_output=True,
        )  # fmt: skip
        assert sol.success
        out[sel] = sol.y.T
        x = sol.sol(t_b)
    return out


def test_payload_step_matches_the_jumped_dop853_reference() -> None:
    p = defaults().with_values(**{"road.type": "bump", "sim.duration": 2.5, "road.bump_start": 0.3, **PAYLOAD})
    u = (250.0, -150.0)
    runner = PlantRunner(p)
    rows = make_road(p).rows(p.sim.steps, p.sim.dt)
    xs = [runner.x]
    for k in range(p.sim.steps):
        runner.advance(u, rows[k])
        xs.append(runner.x)
    got = np.array(xs)
    t = np.arange(got.shape[0]) * p.sim.dt
    ref = _reference(p, u, t)
    dev = np.max(np.abs(got[:, [0, 2, 4, 6]] - ref[:, [0, 2, 4, 6]]))
    assert dev < 1e-8
    # the same plant without the step is far from the jumped reference: the step is really there
    plain = defaults().with_values(**{"road.type": "bump", "sim.duration": 2.5, "road.bump_start": 0.3})
    runner = PlantRunner(plain)
    xs = [runner.x]
    for k in range(plain.sim.steps):
        runner.advance(u, rows[k])
        xs.append(runner.x)
    assert np.max(np.abs(np.array(xs)[:, 0] - ref[:, 0])) > 1e-4


def test_state_rows_report_the_loaded_body_from_the_step_on() -> None:
    p = defaults().with_values(**{"sim.duration": 2.0, **PAYLOAD})
    run = simulate(p)
    k_p = p.vehicle.payload_step_index(p.sim.dt)
    assert k_p == 1200
    st = run.topics[STATE.name]
    i = STATE.index
    # heave acceleration of the row = -(net suspension force)/M with the mass in effect at that row
    for k, M in ((k_p - 1, p.vehicle.M), (k_p, p.vehicle.M + 350.0), (k_p + 1, p.vehicle.M + 350.0)):
        row = st[k]
        F = p.vehicle.k_f * row[i("d_f")] + p.vehicle.c_f * row[i("d_f_dot")] - row[i("u_f")]
        F += p.vehicle.k_r * row[i("d_r")] + p.vehicle.c_r * row[i("d_r_dot")] - row[i("u_r")]
        assert row[i("z_c_ddot")] == pytest.approx(-F / M, rel=1e-12)


def test_energy_balance_stays_exact_across_the_step() -> None:
    """The stored energy jumps by the payload's kinetic energy at the step, and the balance with
    W_payload closes as tightly as the same run's without the step (smooth road: the bump)."""
    base = {"road.type": "bump", "sim.duration": 3.0, "road.bump_start": 0.6, "controller.algorithm": "composite"}
    with_step = defaults().with_values(**base, **{**PAYLOAD, "vehicle.payload_t": 0.75})  # on the bump
    without = defaults().with_values(**base)
    bal_p = energy_balance(simulate(with_step).as_fields()[STATE.name], with_step.vehicle)
    bal_0 = energy_balance(simulate(without).as_fields()[STATE.name], without.vehicle)
    rel_p = abs(bal_p["residual"][-1]) / bal_p["W_gross"][-1]
    rel_0 = abs(bal_0["residual"][-1]) / bal_0["W_gross"][-1]
    st = simulate(with_step).as_fields()[STATE.name]
    k_p = 750
    expected = 0.5 * 350.0 * st["z_c_dot"][k_p] ** 2 + 0.5 * 120.0 * st["phi_dot"][k_p] ** 2
    assert bal_p["W_payload"][k_p - 1] == 0.0
    assert bal_p["W_payload"][-1] == pytest.approx(expected, rel=1e-12)
    assert expected > 1e-4  # the body was moving at the step: there was energy to account for
    assert rel_p < 1e-5 and rel_p < 1.5 * rel_0
    # without the payload term the balance would not close: the term is what keeps it exact
    assert abs(bal_p["residual"][-1] + bal_p["W_payload"][-1]) > 10 * abs(bal_p["residual"][-1])


def test_the_controller_is_not_told_and_the_metrics_judge_against_the_loaded_truth() -> None:
    overrides = {"sim.duration": 4.0, **PAYLOAD}
    composite = simulate(defaults().with_values(**overrides, **{"controller.algorithm": "composite"}))
    conventional = simulate(defaults().with_values(**overrides, **{"controller.algorithm": "conventional"}))
    assert not [f.name for f in fields(ControllerParams) if "payload" in f.name]  # nothing to tell it with
    m_comp = run_metrics(composite.as_fields(), composite.params)
    m_conv = run_metrics(conventional.as_fields(), conventional.params)
    assert m_comp["estimate_M_final"]["value"] > 1200.0  # the composite law follows the load
    assert m_conv["estimate_M_final"]["value"] < 1050.0  # the conventional law hardly moves
    truth = 1100.0 + 350.0
    assert m_comp["estimate_M_rel_error"]["value"] == pytest.approx(
        (m_comp["estimate_M_final"]["value"] - truth) / truth, rel=1e-12
    )


def test_no_step_by_default_and_bad_payloads_are_refused() -> None:
    p = defaults()
    assert not p.vehicle.has_payload_step
    a = simulate(p.with_values(**{"sim.duration": 0.5}))
    b = simulate(p.with_values(**{"sim.duration": 0.5, "vehicle.payload_t": 0.1}))  # a time, but no step
    np.testing.assert_array_equal(a.topics[STATE.name], b.topics[STATE.name])
    with pytest.raises(ParamError, match=r"parameter 'vehicle.payload_dM'.*allowed: > -1100"):
        p.with_values(**{"vehicle.payload_dM": -1100.0})
    with pytest.raises(ParamError, match=r"parameter 'vehicle.payload_dI'.*\[-5000, 5000\]"):
        p.with_values(**{"vehicle.payload_dI": 6000.0})
    # a step at t = 0 is a heavier vehicle from the start
    at_zero = simulate(p.with_values(**{"sim.duration": 0.5, "vehicle.payload_t": 0.0, "vehicle.payload_dM": 100.0}))
    heavier = simulate(p.with_values(**{"sim.duration": 0.5, "vehicle.M": 1200.0}))
    np.testing.assert_allclose(
        at_zero.topics[STATE.name][:, 2:10], heavier.topics[STATE.name][:, 2:10], rtol=0, atol=1e-15
    )
