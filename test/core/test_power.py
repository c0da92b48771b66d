"""Power and energy (MODEL.md section 7) against analytic integrals, and row-by-row vs vectorised."""

from __future__ import annotations

import math

import numpy as np
import pytest

from halfcar_ros.core.params import defaults
from halfcar_ros.core.power import PowerMonitor, damper_force, power_arrays, split_trapezoid
from halfcar_ros.topics import POWER, STATE

H = 1e-3


def _rows(t: np.ndarray, **fields: np.ndarray | float) -> np.ndarray:
    rows = np.zeros((t.size, STATE.size))
    rows[:, 0] = t
    rows[:, 1] = np.arange(t.size)
    for name, value in fields.items():
        rows[:, STATE.index(name)] = value
    return rows


def _monitor(rows: np.ndarray, params=None) -> np.ndarray:
    mon = PowerMonitor(params or defaults())
    return np.vstack([mon.update(r) for r in rows])


def _field(out: np.ndarray, name: str) -> np.ndarray:
    return out[:, POWER.index(name)]


def _as_dict(rows: np.ndarray) -> dict[str, np.ndarray]:
    return {name: rows[:, i] for i, name in enumerate(STATE.fields)}


def test_sine_power_trace_energies_match_analytic_integrals() -> None:
    # constant force U with travel rate (A/U) sin(w t): P = A sin(w t), 1.3 periods
    A, U, w = 250.0, 1000.0, 2 * math.pi * 2.0
    T = 1.3 * 2 * math.pi / w
    t = np.arange(0.0, T + H / 2, H)
    T = float(t[-1])
    out = _monitor(_rows(t, u_f=U, d_f_dot=(A / U) * np.sin(w * t)))
    net = A / w * (1 - math.cos(w * T))
    # positive lobes: [0, pi/w] and [2pi/w, T]; negative lobe [pi/w, 2pi/w]
    consumed = 2 * A / w + A / w * (1 - math.cos(w * T))
    regen = 2 * A / w
    # the trapezoid's own error here is (h^2/12) |P'(T) - P'(0)| = 3.4e-4 J (1.3e-5 of net)
    assert _field(out, "e_act")[-1] == pytest.approx(net, rel=5e-5)
    assert _field(out, "e_consumed")[-1] == pytest.approx(consumed, rel=5e-5)
    assert _field(out, "e_regen")[-1] == pytest.approx(regen, rel=5e-5)
    assert _field(out, "p_act") == pytest.approx(A * np.sin(w * t), abs=1e-9)
    assert _field(out, "u_sq_integral")[-1] == pytest.approx(U * U * T, rel=1e-12)
    assert _field(out, "p_act_avg")[-1] == pytest.approx(net / T, rel=5e-5)


def test_consumed_minus_regen_equals_net_to_round_off() -> None:
    rng = np.random.default_rng(3)
    n = 3000
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))  # uneven sampling too
    rows = _rows(
        t,
        u_f=rng.normal(0, 1000, n),
        u_r=rng.normal(0, 1000, n),
        d_f_dot=rng.normal(0, 0.1, n),
        d_r_dot=rng.normal(0, 0.1, n),
    )
    out = _monitor(rows)
    net, cons, regen = (_field(out, f) for f in ("e_act", "e_consumed", "e_regen"))
    gross = cons[-1] + regen[-1]
    assert np.max(np.abs(cons - regen - net)) < 1e-12 * gross
    assert np.all(np.diff(cons) >= 0) and np.all(np.diff(regen) >= 0)


def test_split_trapezoid_crossing_is_exact() -> None:
    # line from 2 to -1 over h = 3: zero at 2, positive triangle 2*2/2 = 2, negative 1*1/2 = 0.5
    assert split_trapezoid(2.0, -1.0, 3.0) == pytest.approx((1.5, 2.0, 0.5))
    assert split_trapezoid(-1.0, 2.0, 3.0) == pytest.approx((1.5, 2.0, 0.5))
    assert split_trapezoid(1.0, 3.0, 1.0) == (2.0, 2.0, 0.0)
    assert split_trapezoid(-1.0, -3.0, 1.0) == (-2.0, 0.0, 2.0)


def test_held_force_is_integrated_with_the_interval_it_was_applied_over() -> None:
    # u_k is held over [t_(k-1), t_k] (topics timing convention): the delivered work of interval k
    # is u_k * (d(t_k) - d(t_(k-1))) exactly; with d(t) = D sin(v t) and u_k = U cos(w t_k)
    U, D, v, w = 2000.0, 0.05, 2 * math.pi * 1.5, 2 * math.pi * 3.0
    t = np.arange(0.0, 2.0 + H / 2, H)
    u = U * np.cos(w * t)
    d = D * np.sin(v * t)
    out = _monitor(_rows(t, u_f=u, d_f_dot=D * v * np.cos(v * t)))
    exact = float(np.sum(u[1:] * np.diff(d)))
    assert _field(out, "e_act")[-1] == pytest.approx(exact, rel=1e-5, abs=1e-6 * U * D)
    assert _field(out, "u_sq_integral")[-1] == pytest.approx(float(np.sum(u[1:] ** 2) * H), rel=1e-12)


@pytest.mark.parametrize("asymmetric", [False, True])
def test_paper_power_of_a_damper_stroke(asymmetric: bool) -> None:
    # z_c_dot = V cos(w t), wheels still, no pitch, u = 0: d_f_dot = z_c_dot, P_paper_f = c V^2 cos^2
    p = defaults().with_values(
        **{"vehicle.damper_asymmetric": asymmetric, "vehicle.c_f_comp": 900.0, "vehicle.c_r_comp": 700.0}
    )
    V, w = 0.2, 2 * math.pi * 2.0
    t = np.arange(0.0, 2.0 + H / 2, H)  # four whole periods
    vel = V * np.cos(w * t)
    out = _monitor(_rows(t, z_c_dot=vel, d_f_dot=vel, d_r_dot=vel), p)
    c_f, c_r = p.vehicle.c_f, p.vehicle.c_r
    cf_comp, cr_comp = (900.0, 700.0) if asymmetric else (c_f, c_r)
    T = 2.0
    assert _field(out, "e_paper_f")[-1] == pytest.approx((c_f + cf_comp) * V * V * T / 4, rel=1e-5)
    assert _field(out, "e_paper_r")[-1] == pytest.approx((c_r + cr_comp) * V * V * T / 4, rel=1e-5)
    assert _field(out, "p_paper_avg_f")[-1] == pytest.approx((c_f + cf_comp) * V * V / 4, rel=1e-5)
    assert _field(out, "e_act")[-1] == 0.0


def test_paper_power_sees_heave_only_while_the_actuator_power_sees_pitch_too() -> None:
    # pure pitch: body heave and wheels still, phi_dot = W sin(w t), travel rates a phi_dot and -b phi_dot
    # (small angle), constant forces: P_paper = (F_d + u)(z_c_dot - z_w_dot) = 0 at every sample, while
    # P_act = u_f a phi_dot - u_r b phi_dot
    p = defaults()
    a, b = p.vehicle.a, p.vehicle.b
    W, w, U_f, U_r = 0.3, 2 * math.pi * 1.5, 800.0, -500.0
    t = np.arange(0.0, 0.5 + H / 2, H)
    T = float(t[-1])
    phi_dot = W * np.sin(w * t)
    out = _monitor(_rows(t, phi_dot=phi_dot, d_f_dot=a * phi_dot, d_r_dot=-b * phi_dot, u_f=U_f, u_r=U_r), p)
    for name in ("p_paper_f", "p_paper_r", "e_paper_f", "e_paper_r"):
        assert np.all(_field(out, name) == 0.0), name
    np.testing.assert_allclose(_field(out, "p_act"), (U_f * a - U_r * b) * phi_dot, rtol=1e-12)
    net = (U_f * a - U_r * b) * W / w * (1 - math.cos(w * T))
    assert _field(out, "e_act")[-1] == pytest.approx(net, rel=1e-4)


def test_first_sample_average_is_the_instantaneous_value() -> None:
    t = np.array([0.0, 0.001, 0.002])
    out = _monitor(_rows(t, u_f=100.0, d_f_dot=np.array([0.5, 0.5, 0.5]), z_c_dot=0.5))
    assert _field(out, "p_act_avg")[0] == pytest.approx(50.0)
    assert _field(out, "p_paper_avg_f")[0] == _field(out, "p_paper_f")[0]
    assert _field(out, "e_act")[0] == 0.0 and _field(out, "e_consumed")[0] == 0.0
    assert list(out[:, 0]) == list(t) and list(out[:, 1]) == [0.0, 1.0, 2.0]


@pytest.mark.parametrize("asymmetric", [False, True])
def test_update_and_vectorised_path_agree(asymmetric: bool) -> None:
    p = defaults().with_values(**{"vehicle.damper_asymmetric": asymmetric, "vehicle.c_f_comp": 800.0})
    rng = np.random.default_rng(7)
    n = 800
    t = np.arange(n) * H
    rows = _rows(t, **{name: rng.normal(0, 1, n) for name in STATE.fields[2:]})
    rows[:, STATE.index("u_f")] *= 1000
    rows[:, STATE.index("u_r")] *= 1000
    out = _monitor(rows, p)
    vec = power_arrays(_as_dict(rows), p)
    assert tuple(vec) == POWER.fields
    for i, name in enumerate(POWER.fields):
        np.testing.assert_allclose(out[:, i], vec[name], rtol=1e-12, atol=1e-12, err_msg=name)


def test_damper_model_agrees_with_the_plant() -> None:
    from halfcar_ros.core.plant import HalfCarPlant

    p = defaults().with_values(**{"vehicle.damper_asymmetric": True, "vehicle.c_f_comp": 600.0})
    plant = HalfCarPlant(p.vehicle)
    v = p.vehicle
    for zc_dot in (-0.3, 0.0, 0.2):
        x = [0.0, zc_dot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        _, F_df, _, F_dr = plant.suspension_forces(x)
        assert damper_force(zc_dot, v.c_f, v.c_f_comp, True) == pytest.approx(F_df)
        assert damper_force(zc_dot, v.c_r, v.c_r_comp, True) == pytest.approx(F_dr)
