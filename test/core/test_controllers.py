"""Controllers (MODEL.md sections 5, 6 and 10): control law, adaptive laws, projection, the seed scenario.

References used here, none of them the controller's own code: the analytic error dynamics of
backstepping integrated by ``scipy.integrate.solve_ivp``; a separate test plant of the
control-oriented model integrated with RK4 in this file; the parameter bounds; the plant's truth
(M = 1100 kg, I = 580 kg m^2) for the adaptive estimates; ``scipy.special.expit`` for the seed's
sigmoid.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.special import expit

from halfcar_ros.core.controllers import Controller, backstepping, make_controller, project
from halfcar_ros.core.params import Params, load_params
from halfcar_ros.core.simulation import RunResult, simulate
from halfcar_ros.topics import CONTROLLER_STATE, STATE, FloatArray

CONFIG = Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml"
CS = CONTROLLER_STATE.index
M_TRUE, I_TRUE = 1100.0, 580.0


def seed_params(**overrides: float | str | bool) -> Params:
    return load_params(CONFIG).with_values(**overrides)


def state_row(**fields: float) -> FloatArray:
    row = np.zeros(STATE.size)
    for name, value in fields.items():
        row[STATE.index(name)] = value
    return row


# ---------------------------------------------------------------------------------------------
# tanh = the seed's 2 sigmoid(2 e) - 1
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("e", [-30.0, -3.0, -0.5, -1e-3, 0.0, 1e-8, 0.02, 0.7, 2.0, 19.0])
def test_tanh_is_the_seeds_sigmoid(e: float) -> None:
    assert math.tanh(e) == pytest.approx(2.0 * float(expit(2.0 * e)) - 1.0, rel=1e-12, abs=1e-15)


def test_backstepping_helper_uses_the_sigmoid_form() -> None:
    k_a, k_b = 3.0, 7.0
    q, q_dot, q_d, q_d_dot, q_d_ddot = 0.3, -0.2, 0.1, 0.05, -0.4
    sig = lambda x: 2.0 * float(expit(2.0 * x)) - 1.0  # noqa: E731 - the seed's notation
    e_1 = q - q_d
    e_2 = q_dot - (q_d_dot - k_a * sig(e_1))
    alpha_dot = q_d_ddot - k_a * (1.0 - sig(e_1) ** 2) * (q_dot - q_d_dot)
    got = backstepping(q, q_dot, q_d, q_d_dot, q_d_ddot, k_a, k_b)
    assert got == pytest.approx((e_1, e_2, alpha_dot - e_1 - k_b * sig(e_2)), rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Control law with exact parameters on a plant that matches the control model
# ---------------------------------------------------------------------------------------------
class ControlModelPlant:
    """Body of MODEL section 5 with the wheels clamped: constant arms, the known spring/damper model.

    State (z_c, z_c_dot, phi, phi_dot); travel d_f = z_c + a phi, d_r = z_c - b phi.  The command is
    held over each step (zero-order hold) and the step is integrated with RK4 substeps.
    """

    def __init__(self, p: Params, x0: tuple[float, float, float, float]) -> None:
        self.v = p.vehicle
        self.x = np.array(x0, dtype=float)
        self.u = (0.0, 0.0)

    def forces(self, x: FloatArray) -> tuple[float, float, float, float, float, float, float, float]:
        v = self.v
        d_f, d_r = x[0] + v.a * x[2], x[0] - v.b * x[2]
        dd_f, dd_r = x[1] + v.a * x[3], x[1] - v.b * x[3]
        c_f = v.c_f if (not v.damper_asymmetric or dd_f > 0) else v.c_f_comp
        c_r = v.c_r if (not v.damper_asymmetric or dd_r > 0) else v.c_r_comp
        F_f = v.k_f * d_f + v.k_nf * d_f**3 + c_f * dd_f
        F_r = v.k_r * d_r + v.k_nr * d_r**3 + c_r * dd_r
        return d_f, d_r, dd_f, dd_r, F_f, F_r, F_f + F_r, v.a * F_f - v.b * F_r

    def deriv(self, x: FloatArray, u_f: float, u_r: float) -> FloatArray:
        v = self.v
        *_, F_z, F_phi = self.forces(x)
        u_1, u_2 = u_f + u_r, v.a * u_f - v.b * u_r
        return np.array([x[1], (u_1 - F_z) / v.M, x[3], (u_2 - F_phi) / v.I])

    def row(self, t: float, k: int) -> FloatArray:
        d_f, d_r, dd_f, dd_r, *_ = self.forces(self.x)
        acc = self.deriv(self.x, *self.u)
        return state_row(
            t=t, k=float(k), z_c=self.x[0], z_c_dot=self.x[1], phi=self.x[2], phi_dot=self.x[3],
            d_f=d_f, d_r=d_r, d_f_dot=dd_f, d_r_dot=dd_r, z_c_ddot=acc[1], phi_ddot=acc[3],
            u_f=self.u[0], u_r=self.u[1],
        )  # fmt: skip

    def advance(self, u: FloatArray, h: float, substeps: int = 4) -> None:
        u_f, u_r = float(u[0]), float(u[1])
        dt = h / substeps
        x = self.x
        for _ in range(substeps):
            k1 = self.deriv(x, u_f, u_r)
            k2 = self.deriv(x + 0.5 * dt * k1, u_f, u_r)
            k3 = self.deriv(x + 0.5 * dt * k2, u_f, u_r)
            k4 = self.deriv(x + dt * k3, u_f, u_r)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x
        self.u = (u_f, u_r)


def _error_ode(k_a: float, k_b: float, k_c: float, k_d: float):  # type: ignore[no-untyped-def]
    def f(_t: float, e: FloatArray) -> list[float]:
        return [
            e[1] - k_a * math.tanh(e[0]),
            -e[0] - k_b * math.tanh(e[1]),
            e[3] - k_c * math.tanh(e[2]),
            -e[2] - k_d * math.tanh(e[3]),
        ]

    return f


def _exact_parameter_run(rate_hz: float) -> tuple[Params, FloatArray, list[float]]:
    # exact parameters (estimates = truth, no adaptation), no saturation, nonlinear spring and
    # asymmetric damper in both the plant and the known model, distinct gains per channel.
    p = seed_params(
        **{
            "controller.algorithm": "conventional",
            "controller.gamma_1": 0.0,
            "controller.gamma_2": 0.0,
            "controller.M_hat_0": M_TRUE,
            "controller.I_hat_0": I_TRUE,
            "controller.k_1": 3.0,
            "controller.k_2": 5.0,
            "controller.k_3": 4.0,
            "controller.k_4": 7.0,
            "vehicle.u_max": 1.0e8,
            "vehicle.k_nf": 2.0e5,
            "vehicle.k_nr": 3.0e5,
            "vehicle.damper_asymmetric": True,
            "vehicle.c_f_comp": 900.0,
            "vehicle.c_r_comp": 1100.0,
            "sim.rate_hz": rate_hz,
        }
    )
    h = p.sim.dt
    ctl = make_controller(p)
    ctl.step(state_row())  # reference from a body at rest at 0: q_d = 0 for ever
    x0 = (0.4, -0.5, 0.3, 0.8)  # large errors: tanh far from linear
    plant = ControlModelPlant(p, x0)
    n = round(1.5 / h)
    errors = np.empty((n, 4))
    for k in range(n):
        u, cs = ctl.step(plant.row(k * h, k))
        errors[k] = cs[[CS("e_1"), CS("e_2"), CS("e_3"), CS("e_4")]]
        assert cs[CS("saturated")] == 0.0
        plant.advance(u, h)
    c = p.controller
    e0 = [x0[0], x0[1] + c.k_1 * math.tanh(x0[0]), x0[2], x0[3] + c.k_3 * math.tanh(x0[2])]
    return p, errors, e0


def test_closed_loop_errors_follow_the_backstepping_error_dynamics() -> None:
    deviations = []
    for rate in (5000.0, 10000.0):
        p, errors, e0 = _exact_parameter_run(rate)
        np.testing.assert_allclose(errors[0], e0, rtol=1e-12)
        c = p.controller
        t = np.arange(errors.shape[0]) * p.sim.dt
        ref = solve_ivp(_error_ode(c.k_1, c.k_2, c.k_3, c.k_4), (0.0, t[-1]), e0, t_eval=t, rtol=1e-10, atol=1e-12)
        assert ref.success
        deviations.append(np.abs(errors - ref.y.T).max(axis=0))
        # V = (e_1^2 + e_2^2)/2 per channel decreases (V_dot = -k_a e_1 tanh e_1 - k_b e_2 tanh e_2 <= 0)
        for j in (0, 2):
            V = 0.5 * (errors[:, j] ** 2 + errors[:, j + 1] ** 2)
            assert np.all(np.diff(V) <= 1e-12 * V[0]), j
            assert V[-1] < 1e-3 * V[0]
    coarse, fine = deviations
    scale = max(abs(v) for v in e0)
    # the sampled loop (command held over h) follows e_2_dot = -e_1 - k_2 tanh(e_2) to first order in h:
    # 0.4 % of the initial error at h = 0.1 ms, and halving h halves the deviation
    assert fine.max() < 5e-3 * scale, fine
    np.testing.assert_allclose(coarse / fine, 2.0, rtol=0.1)


def test_reference_starts_at_the_measured_state_and_rests_at_T_r() -> None:
    p = seed_params(**{"controller.algorithm": "passive"})
    ctl = make_controller(p)
    _, cs = ctl.step(state_row(t=0.0, z_c=0.02, z_c_dot=0.1, phi=0.01, phi_dot=-0.2))
    assert cs[CS("z_c_ref")] == 0.02 and cs[CS("phi_ref")] == 0.01
    assert cs[CS("z_c_ref_dot")] == pytest.approx(0.1) and cs[CS("phi_ref_dot")] == pytest.approx(-0.2)
    assert cs[[CS("e_1"), CS("e_2"), CS("e_3"), CS("e_4")]].tolist() == [0.0, 0.0, 0.0, 0.0]
    for t in (1.5, 2.0, 7.0):
        _, cs = ctl.step(state_row(t=t, z_c=0.001))
        assert cs[CS("z_c_ref")] == 0.0 and cs[CS("phi_ref")] == 0.0 and cs[CS("e_1")] == 0.001


# ---------------------------------------------------------------------------------------------
# Projection: estimates inside their bounds at every step, for any input
# ---------------------------------------------------------------------------------------------
def test_project_is_eq_25() -> None:
    lo, hi = 1.0 / 1500.0, 1.0 / 900.0
    assert project(hi, hi + 1e-3, lo, hi) == hi  # at the bound, pushing out: stays
    assert project(hi, hi - 1e-5, lo, hi) == hi - 1e-5  # at the bound, pushing in: moves
    assert project(lo, lo - 1.0, lo, hi) == lo
    assert project(0.001, 0.0015, lo, hi) == hi  # a step across the bound stops at it
    assert project(0.001, math.nan, lo, hi) == 0.001  # a NaN update leaves the estimate alone
    assert project(0.001, math.inf, lo, hi) == hi and project(0.001, -math.inf, lo, hi) == lo


wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=1e3),
    st.sampled_from([0.0, 1e300, -1e300, 5e-324, math.inf, -math.inf, math.nan]),
)
ROW_FIELDS = (
    "z_c",
    "z_c_dot",
    "phi",
    "phi_dot",
    "d_f",
    "d_r",
    "d_f_dot",
    "d_r_dot",
    "z_c_ddot",
    "phi_ddot",
    "u_f",
    "u_r",
)
rows_strategy = st.lists(st.tuples(*[wild] * len(ROW_FIELDS)), min_size=1, max_size=25)
log_gain = st.floats(min_value=-12.0, max_value=6.0).map(lambda x: 10.0**x)


@settings(
    max_examples=250, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    algorithm=st.sampled_from(["conventional", "composite"]),
    regression=st.sampled_from(["increment", "filtered", "accelerometer"]),
    gamma_1=log_gain,
    gamma_2=log_gain,
    kappa=st.floats(min_value=0.0, max_value=1e9),
    forgetting=st.floats(min_value=0.0, max_value=1e3),
    start=st.sampled_from(["low", "high", "inside"]),
    rows=rows_strategy,
)
def test_estimates_stay_in_bounds_for_arbitrary_inputs(
    algorithm: str,
    regression: str,
    gamma_1: float,
    gamma_2: float,
    kappa: float,
    forgetting: float,
    start: str,
    rows: list[tuple[float, ...]],
) -> None:
    M0, I0 = {"low": (900.0, 400.0), "high": (1500.0, 800.0), "inside": (1000.0, 500.0)}[start]
    p = seed_params(
        **{
            "controller.algorithm": algorithm,
            "controller.regression": regression,
            "controller.gamma_1": gamma_1,
            "controller.gamma_2": gamma_2,
            "controller.kappa_1": kappa,
            "controller.kappa_2": kappa,
            "controller.forgetting": forgetting,
            "controller.M_hat_0": M0,
            "controller.I_hat_0": I0,
        }
    )
    ctl = make_controller(p)
    u_max = p.vehicle.u_max
    for k, values in enumerate(rows):
        u, cs = ctl.step(state_row(t=k * p.sim.dt, k=float(k), **dict(zip(ROW_FIELDS, values, strict=True))))
        th1, th2 = cs[CS("theta_1_hat")], cs[CS("theta_2_hat")]
        assert 1.0 / 1500.0 <= th1 <= 1.0 / 900.0, (k, th1)
        assert 1.0 / 800.0 <= th2 <= 1.0 / 400.0, (k, th2)
        assert 900.0 * (1 - 1e-15) <= cs[CS("M_hat")] <= 1500.0 * (1 + 1e-15)
        assert 400.0 * (1 - 1e-15) <= cs[CS("I_hat")] <= 800.0 * (1 + 1e-15)
        # the command is always a finite force within the actuator limit
        assert np.all(np.abs(u) <= u_max), u


@pytest.mark.parametrize("algorithm", ["conventional", "composite"])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_adversarial_push_stops_exactly_at_the_bound(algorithm: str, direction: float) -> None:
    # A sustained error with a sustained p of one sign drives p e_2 one way for 20 000 steps at a
    # huge gain, and (composite, accelerometer data) the regression says theta lies beyond the
    # bound: the estimate must reach the bound and sit exactly on it, never beyond.
    p = seed_params(
        **{
            "controller.algorithm": algorithm,
            "controller.regression": "accelerometer",
            "controller.gamma_1": 1e3,
            "controller.gamma_2": 1e3,
        }
    )
    ctl = make_controller(p)
    ctl.step(state_row())
    lo1, hi1 = ctl.theta_1_bounds
    lo2, hi2 = ctl.theta_2_bounds
    u_f = direction * 2e3  # p_1 = u_f (F_z = 0 here), p_2 = a u_f
    target_1, target_2 = (1 / 500, 1 / 300) if direction > 0 else (-1 / 1000, -1 / 1000)
    seen = []
    for k in range(1, 20001):
        # e_2 = z_c_dot + k_1 tanh(z_c) > 0, e_4 likewise
        row = state_row(
            t=k * 1e-3, k=k, z_c=0.05, z_c_dot=0.3, phi=0.05, phi_dot=0.3, u_f=u_f,
            z_c_ddot=target_1 * u_f, phi_ddot=target_2 * p.vehicle.a * u_f,
        )  # fmt: skip
        _, cs = ctl.step(row)
        seen.append((cs[CS("theta_1_hat")], cs[CS("theta_2_hat")]))
    th = np.array(seen)
    assert np.all((th[:, 0] >= lo1) & (th[:, 0] <= hi1)) and np.all((th[:, 1] >= lo2) & (th[:, 1] <= hi2))
    assert th[-1, 0] == (hi1 if direction > 0 else lo1)
    assert th[-1, 1] == (hi2 if direction > 0 else lo2)


def test_passive_commands_zero_but_publishes_errors_and_references() -> None:
    p = seed_params(**{"controller.algorithm": "passive"})
    ctl = make_controller(p)
    ctl.step(state_row(z_c=0.02, phi=0.01))
    u, cs = ctl.step(state_row(t=0.5, k=500.0, z_c=0.03, z_c_dot=0.1, phi=-0.01, d_f=0.02, d_r_dot=0.1))
    assert u.tolist() == [0.0, 0.0] and cs[CS("u_1")] == 0.0 and cs[CS("u_2")] == 0.0
    assert cs[CS("e_1")] == pytest.approx(0.03 - cs[CS("z_c_ref")]) and cs[CS("z_c_ref")] != 0.0
    assert cs[CS("e_3")] == pytest.approx(-0.01 - cs[CS("phi_ref")])
    assert cs[CS("M_hat")] == 1000.0 and cs[CS("I_hat")] == 500.0
    assert cs[CS("F_z")] == pytest.approx(16000.0 * 0.02 + 1600.0 * 0.1)
    assert cs[[CS("P_1"), CS("P_2"), CS("W_1"), CS("W_2"), CS("saturated")]].tolist() == [0.0] * 5


# ---------------------------------------------------------------------------------------------
# The seed scenario (MODEL section 10): closed loop with the physics plant
# ---------------------------------------------------------------------------------------------
@functools.cache
def seed_run(algorithm: str, regression: str = "increment") -> RunResult:
    return simulate(seed_params(**{"controller.algorithm": algorithm, "controller.regression": regression}))


def estimates_at(run: RunResult, t: float) -> tuple[float, float]:
    cs = run.topics[CONTROLLER_STATE.name]
    k = min(round(t / run.params.sim.dt), cs.shape[0] - 1)
    return float(cs[k, CS("M_hat")]), float(cs[k, CS("I_hat")])


def time_into_band(run: RunResult, name: str, truth: float, band: float = 0.02) -> float:
    """First time after which the estimate stays within ``band`` of ``truth`` until the end [s]."""
    x = run.field(CONTROLLER_STATE.name, name)
    outside = np.nonzero(np.abs(x / truth - 1.0) > band)[0]
    return float(run.field(CONTROLLER_STATE.name, "t")[outside[-1] + 1]) if outside.size else 0.0


@pytest.mark.parametrize("regression", ["increment", "filtered", "accelerometer"])
def test_composite_learns_mass_and_inertia_within_2_percent_in_5_s(regression: str) -> None:
    comp = seed_run("composite", regression)
    conv = seed_run("conventional")
    M2, I2 = estimates_at(comp, 2.0)
    M5, I5 = estimates_at(comp, 5.0)
    cM5, cI5 = estimates_at(conv, 5.0)
    tM = time_into_band(comp, "M_hat", M_TRUE)
    tI = time_into_band(comp, "I_hat", I_TRUE)
    message = (
        f"composite ({regression}): M_hat = {M2:.1f} / {M5:.1f} kg and I_hat = {I2:.1f} / {I5:.1f} kg m^2 "
        f"at 2 s / 5 s (within 2 % from {tM:.3f} s / {tI:.3f} s); conventional at 5 s: M_hat = {cM5:.1f} kg, "
        f"I_hat = {cI5:.1f} kg m^2; truth {M_TRUE:g} kg, {I_TRUE:g} kg m^2, initial guesses 1000, 500"
    )
    print("\n" + message)
    assert abs(M5 / M_TRUE - 1.0) < 0.02 and abs(I5 / I_TRUE - 1.0) < 0.02, message
    assert tM < 5.0 and tI < 5.0, message
    # the conventional law does not learn: it stays near its initial guess
    assert abs(cM5 / M_TRUE - 1.0) > 0.05 and abs(cI5 / I_TRUE - 1.0) > 0.05, message


def rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def test_ride_and_saturation_in_the_seed_scenario() -> None:
    runs = {name: seed_run(name) for name in ("passive", "conventional", "composite")}
    acc = {name: rms(r.field(STATE.name, "z_c_ddot")) for name, r in runs.items()}
    pitch = {name: rms(r.field(STATE.name, "phi_ddot")) for name, r in runs.items()}
    sat = {name: float(r.field(CONTROLLER_STATE.name, "saturated").mean()) for name, r in runs.items()}
    message = f"RMS z_c_ddot {acc} m/s^2, RMS phi_ddot {pitch} rad/s^2, share of steps saturated {sat}"
    print("\n" + message)
    for name in ("conventional", "composite"):
        assert acc[name] < 0.1 * acc["passive"] and pitch[name] < 0.1 * pitch["passive"], message
        assert sat[name] < 0.02, message  # the actuators clip only briefly (the road's start-up transient)
    assert sat["passive"] == 0.0


def test_controller_state_fields_are_consistent() -> None:
    run = seed_run("composite")
    cs = run.topics[CONTROLLER_STATE.name]
    u = run.topics["/halfcar/command"][:, 2:4]
    s = run.topics[STATE.name][:-1]
    v = run.params.vehicle
    np.testing.assert_allclose(cs[:, CS("M_hat")] * cs[:, CS("theta_1_hat")], 1.0, rtol=1e-14)
    np.testing.assert_allclose(cs[:, CS("I_hat")] * cs[:, CS("theta_2_hat")], 1.0, rtol=1e-14)
    np.testing.assert_allclose(cs[:, CS("u_1")], u[:, 0] + u[:, 1], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(cs[:, CS("u_2")], v.a * u[:, 0] - v.b * u[:, 1], rtol=1e-12, atol=1e-9)
    # F_z, F_phi from the measured travel with the known linear spring and damper
    F_f = v.k_f * s[:, STATE.index("d_f")] + v.c_f * s[:, STATE.index("d_f_dot")]
    F_r = v.k_r * s[:, STATE.index("d_r")] + v.c_r * s[:, STATE.index("d_r_dot")]
    np.testing.assert_allclose(cs[:, CS("F_z")], F_f + F_r, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(cs[:, CS("F_phi")], v.a * F_f - v.b * F_r, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(cs[:, CS("t")], s[:, STATE.index("t")])
    np.testing.assert_array_equal(cs[:, CS("k")], np.arange(cs.shape[0]))
    clipped = np.abs(u).max(axis=1) >= v.u_max
    np.testing.assert_array_equal(cs[:, CS("saturated")] == 1.0, clipped)
    assert clipped.any()
    # the regression data: P grows with the excitation, W = P theta_tilde shrinks relative to P theta
    P_1 = cs[:, CS("P_1")]
    assert P_1[0] == 0.0 and np.all(P_1[1:] > 0.0)
    k = round(2.0 / run.params.sim.dt)
    assert abs(cs[k, CS("W_1")]) < 0.02 * P_1[k] * cs[k, CS("theta_1_hat")]
    conv = seed_run("conventional").topics[CONTROLLER_STATE.name]
    assert not conv[:, [CS("P_1"), CS("P_2"), CS("W_1"), CS("W_2")]].any()


def test_reset_restarts_the_reference_and_the_estimates() -> None:
    p = seed_params()
    ctl: Controller = make_controller(p)
    rows = seed_run("composite").topics[STATE.name][:50]
    first = [ctl.step(r)[1] for r in rows]
    ctl.reset()
    again = [ctl.step(r)[1] for r in rows]
    np.testing.assert_array_equal(np.array(first), np.array(again))


def test_the_sampled_data_regression_must_average_the_force_over_the_step() -> None:
    # MODEL section 6, recomputed from a recorded run (no controller code): the velocity increment
    # over a step against the held command minus the trapezoid mean of F fits M to 0.1 %; pairing
    # the command with the force at the start of the step (rectangle rule) is swamped.
    run = seed_run("composite")
    h = run.params.sim.dt
    z_c_dot = run.field(STATE.name, "z_c_dot")
    u = run.topics[STATE.name][:, [STATE.index("u_f"), STATE.index("u_r")]].sum(axis=1)  # applied over [k-1, k]
    v = run.params.vehicle
    F_z = sum(
        c * run.field(STATE.name, name)
        for c, name in ((v.k_f, "d_f"), (v.k_r, "d_r"), (v.c_f, "d_f_dot"), (v.c_r, "d_r_dot"))
    )
    y = np.diff(z_c_dot) / h
    trapezoid = u[1:] - 0.5 * (F_z[:-1] + F_z[1:])
    rectangle = u[1:] - F_z[:-1]
    M_trapezoid = float(trapezoid @ trapezoid / (trapezoid @ y))
    M_rectangle = float(rectangle @ rectangle / (rectangle @ y))
    assert abs(M_trapezoid / M_TRUE - 1.0) < 1e-3, M_trapezoid
    assert abs(M_rectangle / M_TRUE - 1.0) > 0.3, M_rectangle


@pytest.mark.parametrize("regression", ["increment", "filtered"])
def test_increment_data_needs_consecutive_rows(regression: str) -> None:
    # realtime mode may drop or repeat a state row: the velocity increment across the gap is not
    # one held command's effect, so that sample must not enter P, Q
    ctl = make_controller(seed_params(**{"controller.regression": regression}))

    def row(k: int, z_c_dot: float) -> FloatArray:
        return state_row(t=k * 1e-3, k=float(k), z_c_dot=z_c_dot, d_f=0.01, u_f=300.0, u_r=200.0)

    P = [ctl.step(row(k, v))[1][CS("P_1")] for k, v in ((0, 0.0), (1, 0.001), (3, 0.003), (3, 0.003), (4, 0.004))]
    assert P[0] == 0.0 and P[1] > 0.0
    assert P[2] == P[1] and P[3] == P[1]  # gap, then a repeated row: skipped
    assert P[4] > P[1]


# ---------------------------------------------------------------------------------------------
# The controller against MODEL.md sections 5 and 6 written out again here, step by step
# ---------------------------------------------------------------------------------------------
def _spec_reference(q0: float, v0: float, T: float, t: float) -> tuple[float, float, float]:
    """q_d, q_d_dot, q_d_ddot of the quartic (1 - s)^3 (q0 + (3 q0 + v0 T) s), s = t / T; 0 from T on."""
    if t >= T:
        return 0.0, 0.0, 0.0
    c = 3.0 * q0 + v0 * T
    quartic = np.polynomial.Polynomial([q0, c - 3.0 * q0, 3.0 * q0 - 3.0 * c, 3.0 * c - q0, -c])  # in s
    s = t / T
    return float(quartic(s)), float(quartic.deriv(1)(s)) / T, float(quartic.deriv(2)(s)) / T**2


def _spec_controller(p: Params, states: FloatArray) -> FloatArray:
    """Columns u_f, u_r, theta_1_hat, theta_2_hat, e_2, e_4 for each state row, from MODEL.md alone.

    Known suspension force with the cubic spring and the asymmetric damper; backstepping errors and
    law; conventional law theta += h gamma p e_2, or the composite law, semi-implicit in W = P theta - Q
    with P, Q forgotten at exp(-l h); clipping to the bounds; allocation and saturation per corner.
    """
    v, c, h = p.vehicle, p.controller, p.sim.dt
    S = STATE.index

    def force(d: float, d_dot: float, k: float, k_n: float, c_ext: float, c_comp: float) -> float:
        damping = c_comp if (v.damper_asymmetric and d_dot <= 0.0) else c_ext
        return k * d + k_n * d**3 + damping * d_dot

    theta = [1.0 / c.M_hat_0, 1.0 / c.I_hat_0]
    bounds = [(1.0 / c.M_max, 1.0 / c.M_min), (1.0 / c.I_max, 1.0 / c.I_min)]
    gains = [(c.k_1, c.k_2), (c.k_3, c.k_4)]
    gamma, kappa = [c.gamma_1, c.gamma_2], [c.kappa_1, c.kappa_2]
    P, Q, p_filt, y_filt = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
    lam, decay = math.exp(-h / c.filter_tau), math.exp(-c.forgetting * h)
    previous: tuple[list[float], list[float]] | None = None
    out = np.empty((states.shape[0], 6))
    for k, r in enumerate(states):
        F_f = force(r[S("d_f")], r[S("d_f_dot")], v.k_f, v.k_nf, v.c_f, v.c_f_comp)
        F_r = force(r[S("d_r")], r[S("d_r_dot")], v.k_r, v.k_nr, v.c_r, v.c_r_comp)
        F = [F_f + F_r, v.a * F_f - v.b * F_r]
        applied = [r[S("u_f")] + r[S("u_r")], v.a * r[S("u_f")] - v.b * r[S("u_r")]]
        q, q_dot = [r[S("z_c")], r[S("phi")]], [r[S("z_c_dot")], r[S("phi_dot")]]
        if k == 0:
            q_start, v_start = list(q), list(q_dot)
        u, e_2 = [0.0, 0.0], [0.0, 0.0]
        for j in (0, 1):
            q_d, q_d_dot, q_d_ddot = _spec_reference(q_start[j], v_start[j], c.T_r, r[0])
            k_a, k_b = gains[j]
            e1 = q[j] - q_d
            alpha = q_d_dot - k_a * math.tanh(e1)
            e_2[j] = q_dot[j] - alpha
            alpha_dot = q_d_ddot - k_a * (1.0 - math.tanh(e1) ** 2) * (q_dot[j] - q_d_dot)
            p_j = applied[j] - F[j]
            if c.algorithm == "conventional":
                new = theta[j] + h * gamma[j] * p_j * e_2[j]
            else:
                data: tuple[float, float] | None = None
                if c.regression == "accelerometer":
                    data = (p_j, r[S("z_c_ddot") if j == 0 else S("phi_ddot")])
                elif previous is not None:
                    data = (applied[j] - 0.5 * (previous[0][j] + F[j]), (q_dot[j] - previous[1][j]) / h)
                    if c.regression == "filtered":
                        p_filt[j] = lam * p_filt[j] + (1.0 - lam) * data[0]
                        y_filt[j] = lam * y_filt[j] + (1.0 - lam) * data[1]
                        data = (p_filt[j], y_filt[j])
                if data is not None:
                    P[j] = decay * P[j] + h * data[0] ** 2
                    Q[j] = decay * Q[j] + h * data[0] * data[1]
                new = (theta[j] + h * gamma[j] * (p_j * e_2[j] + kappa[j] * Q[j])) / (
                    1.0 + h * gamma[j] * kappa[j] * P[j]
                )
            theta[j] = min(max(new, bounds[j][0]), bounds[j][1])
            u[j] = F[j] + (alpha_dot - e1 - k_b * math.tanh(e_2[j])) / theta[j]
        previous = (F, q_dot)
        u_f = (v.b * u[0] + u[1]) / (v.a + v.b)
        u_r = (v.a * u[0] - u[1]) / (v.a + v.b)
        out[k] = [max(-v.u_max, min(v.u_max, u_f)), max(-v.u_max, min(v.u_max, u_r)), *theta, *e_2]
    return out


@pytest.mark.parametrize(
    ("algorithm", "regression", "nonlinear"),
    [
        ("conventional", "increment", False),
        ("composite", "increment", False),
        ("composite", "filtered", False),
        ("composite", "accelerometer", False),
        ("composite", "increment", True),
    ],
)
def test_commands_and_estimates_equal_model_md_written_out_independently(
    algorithm: str, regression: str, nonlinear: bool
) -> None:
    # the seed scenario starts displaced (2 cm, 0.01 rad, at rest), so the reference quartic is live
    # for T_r; the nonlinear case has cubic springs and asymmetric dampers in plant and controller,
    # and a forgetting rate
    extra: dict[str, float | str | bool] = {}
    if nonlinear:
        extra = {
            "vehicle.k_nf": 2.0e6,
            "vehicle.k_nr": 3.0e6,
            "vehicle.damper_asymmetric": True,
            "vehicle.c_f_comp": 900.0,
            "vehicle.c_r_comp": 1100.0,
            "controller.forgetting": 0.5,
        }
    p = seed_params(
        **{"controller.algorithm": algorithm, "controller.regression": regression, "sim.duration": 3.0}, **extra
    )
    run = simulate(p)
    states = run.topics[STATE.name]
    cs = run.topics[CONTROLLER_STATE.name]
    command = run.topics["/halfcar/command"]
    n = cs.shape[0]
    ours = np.column_stack(
        [
            command[:, 2],
            command[:, 3],
            cs[:, CS("theta_1_hat")],
            cs[:, CS("theta_2_hat")],
            cs[:, CS("e_2")],
            cs[:, CS("e_4")],
        ]
    )
    spec = _spec_controller(p, states[:n])
    for j, name in enumerate(("u_f", "u_r", "theta_1_hat", "theta_2_hat", "e_2", "e_4")):
        scale = float(np.abs(spec[:, j]).max())
        np.testing.assert_allclose(ours[:, j], spec[:, j], rtol=1e-9, atol=1e-11 * scale, err_msg=name)
    # and the run did something: the reference moved, the estimates left their start
    assert np.ptp(cs[:, CS("z_c_ref")]) > 0.01
    if algorithm == "composite":
        assert abs(1.0 / spec[-1, 2] - M_TRUE) < 0.05 * (M_TRUE - p.controller.M_hat_0)


def test_composite_without_the_prediction_error_is_the_conventional_law() -> None:
    conventional = simulate(seed_params(**{"controller.algorithm": "conventional", "sim.duration": 2.0}))
    composite = simulate(
        seed_params(
            **{
                "controller.algorithm": "composite",
                "controller.kappa_1": 0.0,
                "controller.kappa_2": 0.0,
                "sim.duration": 2.0,
            }
        )
    )
    for topic in ("/halfcar/command", STATE.name):
        np.testing.assert_allclose(composite.topics[topic], conventional.topics[topic], rtol=1e-12, atol=1e-15)
    theta = [CS("theta_1_hat"), CS("theta_2_hat")]
    np.testing.assert_allclose(
        composite.topics[CONTROLLER_STATE.name][:, theta],
        conventional.topics[CONTROLLER_STATE.name][:, theta],
        rtol=1e-12,
    )
