"""Every metric of a run: ride, handling, estimation and energy (MODEL.md sections 3, 7, 9).

:func:`run_metrics` computes every metric of a loaded run (``{topic: {field: array}}``, the bag
loader's form) and returns ``{name: {"value": float, "unit": str, "description": str}}``.
Undefined values (a passive run has no parameter estimates; a signal that never settles) are
``nan``.  The building blocks live beside it and are re-exported here:
:mod:`~halfcar_ros.core.signal_stats` (RMS, peak, jerk, settling), :mod:`~halfcar_ros.core.wk_weighting`
(ISO 2631-1 W_k) and :mod:`~halfcar_ros.core.energy_balance` (MODEL.md section 3).

What each metric means is in doc/recording-and-analysis.md; how each is computed where MODEL.md is
silent (the time-domain ISO 2631-1 W_k filter, settling and convergence bands, the saturation
threshold, the energy balance from sampled data) in MODEL.md section 12.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TypedDict

import numpy as np

from halfcar_ros.core.energy_balance import body_inertia, energy_balance, payload_energy, stored_energy
from halfcar_ros.core.params import ADAPTIVE_ALGORITHMS, Params, VehicleParams
from halfcar_ros.core.power import power_arrays
from halfcar_ros.core.signal_stats import jerk_rms, peak, rms, settling_time
from halfcar_ros.core.wk_weighting import WK, weighted_rms, weighted_signal, wk_magnitude, wk_response
from halfcar_ros.topics import CONTROLLER_STATE, POWER, STATE, FloatArray

__all__ = [
    "WK",
    "Metric",
    "body_inertia",
    "energy_balance",
    "jerk_rms",
    "payload_energy",
    "peak",
    "rms",
    "run_metrics",
    "settling_time",
    "stored_energy",
    "weighted_rms",
    "weighted_signal",
    "wk_magnitude",
    "wk_response",
]

Arrays = dict[str, FloatArray]
_SIDES = (("f", "front"), ("r", "rear"))


class Metric(TypedDict):
    """One metric: value (float, ``nan`` if undefined), unit and a one-line description."""

    value: float
    unit: str
    description: str


def _m(value: float, unit: str, description: str) -> Metric:
    return {"value": float(value), "unit": unit, "description": description}


def _convergence_time(t: FloatArray, rel_err: FloatArray, band: float = 0.02) -> float:
    outside = np.nonzero(np.abs(rel_err) > band)[0]
    if rel_err.size == 0:
        return math.nan
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    return math.nan if last == rel_err.size - 1 else float(t[last + 1])


def run_metrics(
    topics: Mapping[str, Mapping[str, FloatArray]], params: Params, estimates: bool | None = None
) -> dict[str, Metric]:
    """Every metric of MODEL sections 7 and 9 (and the section 3 energy balance) of one run.

    ``topics`` maps topic names to ``{field: (n,) array}``; ``/halfcar/state`` is required,
    ``/halfcar/controller_state`` is used when present (tracking errors, estimates) and
    ``/halfcar/power``, when present, is compared with the energy recomputed from the state.
    ``estimates``: whether its ``M_hat``, ``I_hat`` are estimates (default: the law of
    ``controller.algorithm`` is adaptive; an external controller's are, where it publishes them).
    """
    st = _state_arrays(topics)
    v = params.vehicle
    cs_topic = topics.get(CONTROLLER_STATE.name)
    cs = {k: np.asarray(a, dtype=np.float64) for k, a in cs_topic.items()} if cs_topic else {}
    adaptive = params.controller.algorithm in ADAPTIVE_ALGORITHMS if estimates is None else estimates
    out: dict[str, Metric] = {}
    out.update(_run_metrics(st))
    out.update(_ride_metrics(st, params.controller.T_r))
    out.update(_wheel_metrics(st, v))
    out.update(_actuator_metrics(st, v))
    out.update(_tracking_metrics(cs))
    out.update(_estimate_metrics(cs, params, adaptive))
    out.update(_energy_metrics(st, v, topics.get(POWER.name)))
    out.update(_balance_metrics(st, v))
    return out


def _state_arrays(topics: Mapping[str, Mapping[str, FloatArray]]) -> Arrays:
    """The state topic as float arrays, with every STATE field and at least two samples (else ValueError)."""
    if STATE.name not in topics:
        raise ValueError(f"run has no {STATE.name} topic")
    st = {k: np.asarray(v, dtype=np.float64) for k, v in topics[STATE.name].items()}
    missing = [f for f in STATE.fields if f not in st]
    if missing:
        raise ValueError(f"{STATE.name} lacks fields {missing}")
    if st["t"].size < 2:
        raise ValueError(f"{STATE.name} has {st['t'].size} samples; at least 2 are needed")
    return st


def _run_metrics(st: Arrays) -> dict[str, Metric]:
    """Duration, sample count and how the realtime command path held up."""
    t = st["t"]
    return {
        "duration": _m(t[-1] - t[0], "s", "recorded duration (first to last state sample)"),
        "samples": _m(t.size, "", "number of state samples"),
        "hil_command_age_max": _m(
            peak(st["command_age"]),
            "s",
            "largest age of the applied command at a plant step (realtime runs; 0 in lockstep)",
        ),
        "hil_passive_fallback_share": _m(
            float(np.mean(st["passive_fallback"] != 0.0)),
            "",
            "share of plant steps run passive because the command was stale",
        ),
    }


def _ride_metrics(st: Arrays, T_r: float) -> dict[str, Metric]:
    """Ride comfort: body heave and pitch, their accelerations, jerk and settling."""
    out: dict[str, Metric] = {}
    t = st["t"]
    fs = (t.size - 1) / (t[-1] - t[0])
    out["body_disp_peak"] = _m(peak(st["z_c"]), "m", "peak |z_c| (body heave)")
    out["body_disp_rms"] = _m(rms(st["z_c"]), "m", "RMS body heave z_c")
    out["body_acc_rms"] = _m(rms(st["z_c_ddot"]), "m/s^2", "RMS body heave acceleration")
    out["body_acc_peak"] = _m(peak(st["z_c_ddot"]), "m/s^2", "peak |body heave acceleration|")
    out["body_acc_weighted_rms"] = _m(
        weighted_rms(st["z_c_ddot"], fs), "m/s^2", "ISO 2631-1 W_k frequency-weighted RMS heave acceleration a_w"
    )
    out["body_jerk_rms"] = _m(jerk_rms(t, st["z_c_ddot"]), "m/s^3", "RMS heave jerk (jitter of the acceleration)")
    after = t >= t[0] + T_r
    out["body_acc_rms_after_ref"] = _m(
        rms(st["z_c_ddot"][after]), "m/s^2", "RMS heave acceleration for t >= T_r (after the reference comes to rest)"
    )
    out["pitch_acc_rms_after_ref"] = _m(
        rms(st["phi_ddot"][after]), "rad/s^2", "RMS pitch acceleration for t >= T_r (after the reference comes to rest)"
    )
    out["pitch_peak"] = _m(peak(st["phi"]), "rad", "peak |phi| (pitch angle)")
    out["pitch_rms"] = _m(rms(st["phi"]), "rad", "RMS pitch angle")
    out["pitch_acc_rms"] = _m(rms(st["phi_ddot"]), "rad/s^2", "RMS pitch acceleration")
    out["pitch_acc_peak"] = _m(peak(st["phi_ddot"]), "rad/s^2", "peak |pitch acceleration|")
    out["pitch_jerk_rms"] = _m(jerk_rms(t, st["phi_ddot"]), "rad/s^3", "RMS pitch jerk (jitter of the acceleration)")
    out["settling_time_heave"] = _m(
        settling_time(t, st["z_c"]), "s", "time after which |z_c| stays within 2 % of |z_c(0)| (nan: never)"
    )
    out["settling_time_pitch"] = _m(
        settling_time(t, st["phi"]), "s", "time after which |phi| stays within 2 % of |phi(0)| (nan: never)"
    )
    return out


def _wheel_metrics(st: Arrays, v: VehicleParams) -> dict[str, Metric]:
    """Wheels, suspension travel against its limit, and road holding (dynamic tyre-load ratio)."""
    out: dict[str, Metric] = {}
    M_t = body_inertia(st, v)[0]
    for side, name in _SIDES:
        static = v.static_tyre_load_front if side == "f" else v.static_tyre_load_rear
        arm = v.b if side == "f" else v.a
        static_t = (M_t * arm / (v.a + v.b) + (v.m_f if side == "f" else v.m_r)) * v.g
        out[f"wheel_disp_peak_{name}"] = _m(peak(st[f"z_{side}"]), "m", f"peak |z_{side}| ({name} unsprung mass)")
        travel = peak(st[f"d_{side}"])
        out[f"travel_peak_{name}"] = _m(travel, "m", f"peak |d_{side}| ({name} suspension travel)")
        out[f"travel_peak_ratio_{name}"] = _m(
            travel / v.travel_limit, "", f"peak |d_{side}| / travel limit ({v.travel_limit:g} m); < 1 within limit"
        )
        out[f"tyre_load_ratio_peak_{name}"] = _m(
            peak(st[f"F_t{side}"] / static_t) if v.has_payload_step else peak(st[f"F_t{side}"]) / static,
            "",
            f"peak |F_t{side}| / F_{side}0 ({name} dynamic tyre-load ratio, F_{side}0 = {static:.1f} N"
            + (", the loaded body's after the payload step" if v.has_payload_step else "")
            + "); < 1 keeps contact",
        )
    return out


def _actuator_metrics(st: Arrays, v: VehicleParams) -> dict[str, Metric]:
    """Applied actuator forces: peak, RMS and the share of samples at the force limit."""
    out: dict[str, Metric] = {}
    for side, name in _SIDES:
        u = st[f"u_{side}"]
        out[f"u_peak_{name}"] = _m(peak(u), "N", f"peak |u_{side}| (applied {name} actuator force)")
        out[f"u_rms_{name}"] = _m(rms(u), "N", f"RMS u_{side}")
        out[f"u_saturated_share_{name}"] = _m(
            float(np.mean(np.abs(u) >= v.u_max * (1.0 - 1e-9))), "", f"share of samples with |u_{side}| at u_max"
        )
    return out


def _tracking_metrics(cs: Arrays) -> dict[str, Metric]:
    """Heave and pitch tracking errors of the controller (``nan`` without a controller state)."""
    out: dict[str, Metric] = {}
    for field, label, unit in (("e_1", "heave", "m"), ("e_3", "pitch", "rad")):
        e = cs.get(field, np.empty(0))
        out[f"tracking_error_{label}_peak"] = _m(peak(e), unit, f"peak |{field}| ({label} tracking error)")
        out[f"tracking_error_{label}_rms"] = _m(rms(e), unit, f"RMS {field}")
    return out


def _estimate_metrics(cs: Arrays, params: Params, adaptive: bool) -> dict[str, Metric]:
    """Final mass and inertia estimates, their error against the truth in effect, and when they converge."""
    out: dict[str, Metric] = {}
    v = params.vehicle
    for field, truth, label, unit in (
        ("M_hat", v.M + v.payload_dM, "M", "kg"),
        ("I_hat", v.I + v.payload_dI, "I", "kg m^2"),
    ):
        est = cs.get(field, np.empty(0))
        ok = adaptive and est.size > 0
        final = float(est[-1]) if ok else math.nan
        if ok and v.has_payload_step:  # the truth in effect at each controller sample (MODEL.md section 3a)
            truth_t = body_inertia(cs, v)[0 if label == "M" else 1]
            if float(cs["t"][-1]) < v.payload_step_index(params.sim.dt) * params.sim.dt - 1e-9:
                truth = v.M if label == "M" else v.I  # the run ended before the step
        else:
            truth_t = np.full(est.size, truth)
        out[f"estimate_{label}_final"] = _m(final, unit, f"final {field} (truth {truth:g} {unit}; nan: not adaptive)")
        out[f"estimate_{label}_rel_error"] = _m(
            (final - truth) / truth if ok else math.nan, "", f"final ({field} - {label})/{label}, signed"
        )
        out[f"estimate_{label}_converge_time"] = _m(
            _convergence_time(cs["t"], (est - truth_t) / truth_t) if ok else math.nan,
            "s",
            f"time after which |{field} - {label}|/{label} stays within 2 % (nan: never / not adaptive)",
        )
    return out


def _energy_metrics(st: Arrays, v: VehicleParams, recorded: Mapping[str, FloatArray] | None) -> dict[str, Metric]:
    """Actuator energy and power (MODEL section 7), recomputed from the state, the seed paper's formulas, and
    the net energy as recorded on the power topic when there is one."""
    out: dict[str, Metric] = {}
    t = st["t"]
    pw = power_arrays(st, v)
    out["energy_act_net"] = _m(
        pw["e_act"][-1], "J", "net actuator energy int P_act dt, P_act = u_f d_f_dot + u_r d_r_dot"
    )
    out["energy_act_consumed"] = _m(pw["e_consumed"][-1], "J", "consumed actuator energy int max(P_act, 0) dt")
    out["energy_act_regen"] = _m(pw["e_regen"][-1], "J", "regenerable actuator energy int max(-P_act, 0) dt")
    out["power_act_avg"] = _m(pw["p_act_avg"][-1], "W", "average actuator power (1/T) int P_act dt")
    out["power_act_consumed_avg"] = _m(
        pw["e_consumed"][-1] / (t[-1] - t[0]), "W", "average consumed actuator power (1/T) int max(P_act, 0) dt"
    )
    out["power_act_peak"] = _m(peak(pw["p_act"]), "W", "peak |P_act|")
    out["u_sq_integral"] = _m(pw["u_sq_integral"][-1], "N^2 s", "int (u_f^2 + u_r^2) dt (copper-loss proxy)")
    for side, name in _SIDES:
        out[f"energy_paper_{name}"] = _m(
            pw[f"e_paper_{side}"][-1],
            "J",
            f"seed paper's formula (eq. 86-87): int (F_d{side} + u_{side})(z_c_dot - z_{side}_dot) dt",
        )
        out[f"power_paper_avg_{name}"] = _m(
            pw[f"p_paper_avg_{side}"][-1], "W", f"seed paper's average power (eq. 88-89), {name}"
        )
    if recorded is not None and "e_act" in recorded and np.asarray(recorded["e_act"]).size:
        out["energy_act_net_recorded"] = _m(
            float(np.asarray(recorded["e_act"])[-1]), "J", "net actuator energy as recorded on /halfcar/power"
        )
    return out


def _balance_metrics(st: Arrays, v: VehicleParams) -> dict[str, Metric]:
    """The terms of the energy balance (MODEL section 3) at the end of the run and its residual."""
    out: dict[str, Metric] = {}
    bal = energy_balance(st, v)
    out["energy_balance_stored_change"] = _m(
        bal["E"][-1] - bal["E"][0], "J", "E(T) - E(0), stored mechanical energy change"
    )
    out["energy_balance_actuator_net"] = _m(bal["W_act"][-1], "J", "work done by the actuators int P_act dt")
    out["energy_balance_road_work"] = _m(bal["W_road"][-1], "J", "work done by the road int P_road dt")
    out["energy_balance_damper_dissipated"] = _m(bal["W_damp"][-1], "J", "energy dissipated in the suspension dampers")
    out["energy_balance_tyre_dissipated"] = _m(bal["W_tyre_damp"][-1], "J", "energy dissipated in the tyre damping")
    out["energy_balance_residual"] = _m(
        bal["residual"][-1], "J", "E(T)-E(0) - int(P_act - P_damp - P_tyre_damp + P_road) dt (sampled-data integration)"
    )
    gross = bal["W_gross"][-1]
    out["energy_balance_residual_rel"] = _m(
        abs(bal["residual"][-1]) / gross if gross > 0 else math.nan,
        "",
        "|residual| / gross throughput int(|P_act| + P_damp + P_tyre_damp + |P_road|) dt",
    )
    return out
