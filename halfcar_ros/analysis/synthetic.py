"""Synthetic runs with known signals, for testing the analysis end to end (metrics, figures, claims).

The signals are not a solution of the half-car equations; they are chosen so that every metric has
a closed form (see :func:`synthetic_rows`).  Scale factors make one "controller" better than
another by a known amount, so the verdicts of the claims are known too.
"""

from __future__ import annotations

import math

import numpy as np

from halfcar_ros.core.params import Params
from halfcar_ros.core.power import PowerMonitor
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, POWER, ROAD, STATE, FloatArray

#: Amplitudes of the synthetic signals (SI units).
HEAVE_0 = 0.02  # z_c(0) [m], decays as exp(-t/TAU)
PITCH_0 = 0.01  # phi(0) [rad]
TAU = 0.5  # [s]
ACC_AMP = 0.8  # z_c_ddot amplitude [m/s^2] at ACC_FREQ
ACC_FREQ = 5.0  # [Hz] (peaks on the 1 kHz grid)
PITCH_ACC_AMP = 1.5  # phi_ddot amplitude [rad/s^2] at PITCH_ACC_FREQ
PITCH_ACC_FREQ = 2.0  # [Hz]
TRAVEL_F, TRAVEL_R = 0.05, 0.03  # travel amplitudes [m] at 1 Hz
TYRE_F, TYRE_R = 0.5, 0.3  # dynamic tyre-load ratio amplitudes at 2.5 Hz
U_REAR = 1000.0  # constant rear force [N]
RATE_REAR = 0.25  # d_r_dot amplitude [m/s] at 0.5 Hz: P_act = U_REAR RATE_REAR sin(pi t)
SATURATED_UNTIL = 1.0  # u_f = u_max for t <= this [s], then 0
E1_0, E3_0 = 0.01, 0.005  # tracking errors at t = 0, decaying as exp(-t)


def synthetic_rows(
    params: Params,
    controller: str,
    acc_scale: float = 1.0,
    power_scale: float = 1.0,
    estimate_error: float = 0.1,
) -> dict[str, FloatArray]:
    """Rows of every topic (layouts of :mod:`halfcar_ros.topics`) of a synthetic run of ``params.sim``.

    State at ``t_k = k h``, ``k = 0..N``:

    * ``z_c = s HEAVE_0 exp(-t/TAU)``, ``phi = s PITCH_0 exp(-t/TAU)`` (``s = acc_scale``);
    * ``z_c_ddot = s ACC_AMP sin(2 pi ACC_FREQ t)``, ``phi_ddot = s PITCH_ACC_AMP sin(2 pi PITCH_ACC_FREQ t)``;
    * ``d_f = TRAVEL_F sin(2 pi t)``, ``d_r = TRAVEL_R sin(2 pi t)``, ``d_f_dot = 0``,
      ``d_r_dot = power_scale RATE_REAR sin(pi t)``;
    * ``F_tf = TYRE_F F_f0 sin(5 pi t)``, ``F_tr = TYRE_R F_r0 sin(5 pi t)``;
    * adaptive controllers: ``u_f = u_max`` while ``t <= SATURATED_UNTIL`` else 0, ``u_r = U_REAR``
      (passive: both 0);
    * composite: ``M_hat = M (1 + e exp(-t))``, ``I_hat = I (1 - e exp(-2 t))`` (``e = estimate_error``);
      conventional: the initial estimates throughout; ``e_1 = s E1_0 exp(-t)``, ``e_3 = s E3_0 exp(-t)``.
    """
    n = params.sim.steps
    h = params.sim.dt
    k = np.arange(n + 1, dtype=np.float64)
    t = k * h
    st = _state_rows(params, controller, t, k, acc_scale, power_scale)
    road = np.zeros((n + 1, ROAD.size))
    road[:, 0], road[:, 1] = t, k
    monitor = PowerMonitor(params)
    power = np.vstack([monitor.update(row) for row in st])
    assert power.shape[1] == POWER.size
    cmd = np.zeros((n, COMMAND.size))
    cmd[:, 0], cmd[:, 1] = t[:-1], k[:-1]
    cmd[:, 2] = st[1:, STATE.index("u_f")]
    cmd[:, 3] = st[1:, STATE.index("u_r")]
    return {
        ROAD.name: road,
        STATE.name: st,
        POWER.name: power,
        COMMAND.name: cmd,
        CONTROLLER_STATE.name: _controller_state_rows(params, controller, t[:-1], k[:-1], acc_scale, estimate_error),
    }


def _state_rows(
    params: Params, controller: str, t: FloatArray, k: FloatArray, s: float, power_scale: float
) -> FloatArray:
    """The STATE rows of :func:`synthetic_rows` at times ``t`` (steps ``k``); ``s`` is ``acc_scale``."""
    v = params.vehicle
    h = params.sim.dt
    st = np.zeros((t.size, STATE.size))

    def put(name: str, values: FloatArray | float) -> None:
        st[:, STATE.index(name)] = values

    put("t", t)
    put("k", k)
    put("z_c", s * HEAVE_0 * np.exp(-t / TAU))
    put("z_c_dot", -s * HEAVE_0 / TAU * np.exp(-t / TAU))
    put("phi", s * PITCH_0 * np.exp(-t / TAU))
    put("phi_dot", -s * PITCH_0 / TAU * np.exp(-t / TAU))
    put("z_c_ddot", s * ACC_AMP * np.sin(2 * np.pi * ACC_FREQ * t))
    put("phi_ddot", s * PITCH_ACC_AMP * np.sin(2 * np.pi * PITCH_ACC_FREQ * t))
    put("z_f", 0.01 * np.sin(2 * np.pi * t))
    put("z_r", 0.012 * np.sin(2 * np.pi * t))
    put("d_f", TRAVEL_F * np.sin(2 * np.pi * t))
    put("d_r", TRAVEL_R * np.sin(2 * np.pi * t))
    put("d_r_dot", power_scale * RATE_REAR * np.sin(np.pi * t))
    put("F_tf", TYRE_F * v.static_tyre_load_front * np.sin(5 * np.pi * t))
    put("F_tr", TYRE_R * v.static_tyre_load_rear * np.sin(5 * np.pi * t))
    if controller != "passive":
        put("u_f", np.where(t <= SATURATED_UNTIL + 0.5 * h, v.u_max, 0.0))
        put("u_r", U_REAR)
    return st


def _controller_state_rows(
    params: Params, controller: str, tc: FloatArray, kc: FloatArray, s: float, estimate_error: float
) -> FloatArray:
    """The CONTROLLER_STATE rows of :func:`synthetic_rows` at the command times ``tc`` (steps ``kc``)."""
    v = params.vehicle
    cs = np.zeros((tc.size, CONTROLLER_STATE.size))

    def cput(name: str, values: FloatArray | float) -> None:
        cs[:, CONTROLLER_STATE.index(name)] = values

    cput("t", tc)
    cput("k", kc)
    if controller == "composite":
        M_hat = v.M * (1 + estimate_error * np.exp(-tc))
        I_hat = v.I * (1 - estimate_error * np.exp(-2 * tc))
    else:
        M_hat = np.full(tc.size, params.controller.M_hat_0)
        I_hat = np.full(tc.size, params.controller.I_hat_0)
    cput("M_hat", M_hat)
    cput("I_hat", I_hat)
    cput("theta_1_hat", 1.0 / M_hat)
    cput("theta_2_hat", 1.0 / I_hat)
    cput("e_1", s * E1_0 * np.exp(-tc))
    cput("e_3", s * E3_0 * np.exp(-tc))
    return cs


def as_fields(rows: dict[str, FloatArray]) -> dict[str, dict[str, FloatArray]]:
    """``{topic: (n, size) rows}`` -> ``{topic: {field: (n,) array}}`` (the loader's form)."""
    from halfcar_ros.topics import LAYOUTS

    return {topic: {f: r[:, i] for i, f in enumerate(LAYOUTS[topic].fields)} for topic, r in rows.items()}


def expected_consumed_energy(duration: float, power_scale: float = 1.0) -> float:
    """``int max(P_act, 0) dt`` over ``[0, duration]`` of the rear power ``U_REAR RATE_REAR power_scale sin(pi t)``.

    Whole seconds only (each second is one half-wave of area ``2 A / pi``; the even ones are positive).
    """
    amplitude = U_REAR * RATE_REAR * power_scale
    whole = round(duration)
    return sum(2 * amplitude / math.pi for i in range(whole) if i % 2 == 0)
