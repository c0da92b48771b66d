"""Ride, handling, estimation and energy metrics of a run (MODEL.md sections 3, 7, 9).

Pure numpy/scipy functions on arrays, plus :func:`run_metrics`, which computes every metric of a
loaded run (``{topic: {field: array}}``, the bag loader's form) and returns
``{name: {"value": float, "unit": str, "description": str}}``.  Undefined values (a passive run has
no parameter estimates; a signal that never settles) are ``nan``.

What each metric means is in doc/recording-and-analysis.md; how each is computed where MODEL.md is
silent (the time-domain ISO 2631-1 W_k filter, settling and convergence bands, the saturation
threshold, the energy balance from sampled data) in MODEL.md section 12.  :func:`wk_response` is
the analytic W_k; :func:`weighted_rms` defaults to the causal IIR form (``method="iir"``), with the
FFT of the analog response (``"fft"``) as its check.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import TypedDict

import numpy as np
from scipy import signal

from halfcar_ros.core.params import ADAPTIVE_ALGORITHMS, Params, VehicleParams
from halfcar_ros.core.power import damper_force_array, power_arrays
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


class Metric(TypedDict):
    """One metric: value (float, ``nan`` if undefined), unit and a one-line description."""

    value: float
    unit: str
    description: str


# ----------------------------------------------------------------------------------------------
# elementary statistics
# ----------------------------------------------------------------------------------------------
def rms(x: FloatArray) -> float:
    """Root mean square of the samples (``nan`` for an empty array)."""
    x = np.asarray(x, dtype=np.float64)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def peak(x: FloatArray) -> float:
    """Largest absolute sample (``nan`` for an empty array)."""
    x = np.asarray(x, dtype=np.float64)
    return float(np.max(np.abs(x))) if x.size else math.nan


def jerk_rms(t: FloatArray, acc: FloatArray) -> float:
    """RMS of the difference quotient ``diff(acc)/diff(t)`` (units of acc per second)."""
    t = np.asarray(t, dtype=np.float64)
    acc = np.asarray(acc, dtype=np.float64)
    if t.size < 2:
        return math.nan
    return rms(np.diff(acc) / np.diff(t))


def settling_time(t: FloatArray, q: FloatArray, rel: float = 0.02, abs_band: float = 0.0) -> float:
    """First sample time after which ``|q| <= max(rel |q[0]|, abs_band)`` for the rest of the run.

    ``t[0]`` if ``q`` never leaves the band; ``nan`` if the last sample is outside it (not settled).
    """
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if q.size == 0:
        return math.nan
    band = max(rel * abs(float(q[0])), abs_band)
    outside = np.nonzero(np.abs(q) > band)[0]
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    if last == q.size - 1:
        return math.nan
    return float(t[last + 1])


# ----------------------------------------------------------------------------------------------
# ISO 2631-1 W_k
# ----------------------------------------------------------------------------------------------
class _WkParams:
    f1 = 0.4
    f2 = 100.0
    q1 = 1.0 / math.sqrt(2.0)
    q2 = 1.0 / math.sqrt(2.0)
    f3 = 12.5
    f4 = 12.5
    q4 = 0.63
    f5 = 2.37
    q5 = 0.91
    f6 = 3.35
    q6 = 0.91


#: The W_k frequencies [Hz] and quality factors of ISO 2631-1 (MODEL.md section 9).
WK = _WkParams()


def _wk_sections(w: Mapping[str, float]) -> list[tuple[list[float], list[float]]]:
    """Analog sections (numerator, denominator in descending powers of s) of W_k for angular frequencies ``w``."""
    q = WK
    sections: list[tuple[list[float], list[float]]] = []
    if "w1" in w:
        sections.append(([1.0, 0.0, 0.0], [1.0, w["w1"] / q.q1, w["w1"] ** 2]))  # high pass
    if "w2" in w:
        sections.append(([w["w2"] ** 2], [1.0, w["w2"] / q.q2, w["w2"] ** 2]))  # low pass
    w3, w4, w5, w6 = w["w3"], w["w4"], w["w5"], w["w6"]
    sections.append(([1.0 / w3, 1.0], [1.0 / w4**2, 1.0 / (q.q4 * w4), 1.0]))  # a-v transition
    g = (w5 / w6) ** 2
    sections.append(([g / w5**2, g / (q.q5 * w5), g], [1.0 / w6**2, 1.0 / (q.q6 * w6), 1.0]))  # upward step
    return sections


def _angular(prewarp_fs: float | None) -> dict[str, float]:
    q = WK
    out: dict[str, float] = {}
    for name, f in (("w1", q.f1), ("w2", q.f2), ("w3", q.f3), ("w4", q.f4), ("w5", q.f5), ("w6", q.f6)):
        if prewarp_fs is None:
            out[name] = 2.0 * math.pi * f
        elif f < 0.45 * prewarp_fs:
            out[name] = 2.0 * prewarp_fs * math.tan(math.pi * f / prewarp_fs)
        elif name in ("w1", "w2"):
            continue  # band limit not representable at this rate: dropped (see module docstring)
        else:
            raise ValueError(f"sampling rate {prewarp_fs} Hz too low for the W_k weighting (needs > {f / 0.45:.1f} Hz)")
    return out


def wk_response(f: FloatArray | float) -> FloatArray:
    """Complex analog response ``W_k(j 2 pi f)`` of ISO 2631-1 at frequencies ``f`` [Hz]."""
    s = 2j * np.pi * np.asarray(f, dtype=np.float64)
    h = np.ones_like(s)
    for num, den in _wk_sections(_angular(None)):
        h = h * np.polyval(num, s) / np.polyval(den, s)
    return h


def wk_magnitude(f: FloatArray | float) -> FloatArray:
    """``|W_k(f)|`` (dimensionless) at frequencies ``f`` [Hz]."""
    return np.abs(wk_response(f))


@functools.lru_cache(maxsize=64)
def _wk_sos(fs: float) -> FloatArray:
    """Second-order sections of the digital W_k at sampling rate ``fs`` (bilinear, pre-warped per section).

    Cached per rate (a sweep computes it for every run); the array is read-only."""
    sos_rows: list[FloatArray] = []
    for num, den in _wk_sections(_angular(fs)):
        b, a = signal.bilinear(num, den, fs=fs)
        b = np.concatenate((np.zeros(3 - len(b)), b)) if len(b) < 3 else b
        a = np.concatenate((np.zeros(3 - len(a)), a)) if len(a) < 3 else a
        b = np.asarray(b, dtype=np.float64) / a[0]
        a = np.asarray(a, dtype=np.float64) / a[0]
        sos_rows.append(np.concatenate((b, a)))
    sos = np.vstack(sos_rows)
    sos.flags.writeable = False
    return sos


def weighted_signal(x: FloatArray, fs: float, method: str = "iir") -> FloatArray:
    """The W_k-weighted history of acceleration ``x`` [m/s^2] sampled at ``fs`` [Hz] (see module docstring)."""
    x = np.asarray(x, dtype=np.float64)
    if method == "iir":
        return np.asarray(signal.sosfilt(_wk_sos(fs).copy(), x), dtype=np.float64)
    if method == "fft":
        spectrum = np.fft.rfft(x)
        freqs = np.asarray(np.fft.rfftfreq(x.size, d=1.0 / fs), dtype=np.float64)
        return np.asarray(np.fft.irfft(spectrum * wk_response(freqs), n=x.size), dtype=np.float64)
    raise ValueError(f"unknown weighting method '{method}' (allowed: iir, fft)")


def weighted_rms(x: FloatArray, fs: float, method: str = "iir") -> float:
    """ISO 2631-1 frequency-weighted RMS ``a_w`` [m/s^2] of a vertical acceleration history."""
    return rms(weighted_signal(x, fs, method))


# ----------------------------------------------------------------------------------------------
# energy balance (MODEL section 3)
# ----------------------------------------------------------------------------------------------
def body_inertia(state: Mapping[str, FloatArray], vehicle: VehicleParams) -> tuple[FloatArray, FloatArray]:
    """Body mass and pitch inertia in effect at each state sample (MODEL.md section 3a: they jump at the
    payload step), from the samples' own ``t`` and ``k``."""
    t = np.asarray(state["t"], dtype=np.float64)
    k = np.asarray(state["k"], dtype=np.float64)
    span = float(k[-1] - k[0]) if k.size else 0.0
    dt = float(t[-1] - t[0]) / span if span > 0 else 1.0
    M, I = vehicle.mass_at(t, dt)
    return np.asarray(M, dtype=np.float64), np.asarray(I, dtype=np.float64)


def stored_energy(state: Mapping[str, FloatArray], vehicle: VehicleParams) -> FloatArray:
    """Mechanical energy ``E`` [J] at each sample: kinetic + suspension springs + tyre springs (MODEL section 3),
    with the body mass and inertia in effect at that sample (section 3a)."""
    v = vehicle
    s = {k: np.asarray(state[k], dtype=np.float64) for k in STATE.fields if k in state}
    d_f, d_r = s["d_f"], s["d_r"]
    M, I = body_inertia(s, v) if v.has_payload_step else (np.full_like(d_f, v.M), np.full_like(d_f, v.I))
    return np.asarray(
        0.5 * M * s["z_c_dot"] ** 2
        + 0.5 * I * s["phi_dot"] ** 2
        + 0.5 * v.m_f * s["z_f_dot"] ** 2
        + 0.5 * v.m_r * s["z_r_dot"] ** 2
        + 0.5 * v.k_f * d_f**2
        + 0.25 * v.k_nf * d_f**4
        + 0.5 * v.k_r * d_r**2
        + 0.25 * v.k_nr * d_r**4
        + 0.5 * v.k_tf * (s["z_f"] - s["z_rf"]) ** 2
        + 0.5 * v.k_tr * (s["z_r"] - s["z_rr"]) ** 2,
        dtype=np.float64,
    )


def payload_energy(state: Mapping[str, FloatArray], vehicle: VehicleParams) -> FloatArray:
    """Running sum of the kinetic energy the payload brings in at its step (MODEL.md section 3a) [J]:
    ``1/2 dM z_c_dot^2 + 1/2 dI phi_dot^2`` at the first loaded sample after the first sample, 0 before."""
    vz = np.asarray(state["z_c_dot"], dtype=np.float64)
    out = np.zeros_like(vz)
    if not vehicle.has_payload_step or vz.size < 2:
        return out
    M, I = body_inertia(state, vehicle)
    jumps = np.flatnonzero((M[1:] != M[:-1]) | (I[1:] != I[:-1])) + 1
    for j in jumps:
        vp = float(np.asarray(state["phi_dot"], dtype=np.float64)[j])
        gain = 0.5 * (M[j] - M[j - 1]) * float(vz[j]) ** 2 + 0.5 * (I[j] - I[j - 1]) * vp**2
        out[j:] += gain
    return out


def _cumtrapz(t: FloatArray, y: FloatArray) -> FloatArray:
    return np.concatenate(([0.0], np.cumsum(0.5 * np.diff(t) * (y[1:] + y[:-1]))))


def energy_balance(state: Mapping[str, FloatArray], vehicle: VehicleParams) -> dict[str, FloatArray]:
    """Where the energy went, from sampled state (MODEL section 3).

    Returns arrays over the samples: ``E`` (stored) [J], running integrals ``W_act``, ``W_damp``,
    ``W_tyre_damp``, ``W_road`` [J] (``W_damp``, ``W_tyre_damp`` dissipated, >= 0 for passive elements),
    ``W_payload`` (the kinetic energy a payload step brings in, MODEL.md section 3a), ``W_gross``
    (``int |P_act| + P_damp + P_tyre_damp + |P_road|`` + ``|W_payload|``) and ``residual`` =
    ``E - E[0] - (W_act - W_damp - W_tyre_damp + W_road + W_payload)``.
    """
    v = vehicle
    s = {k: np.asarray(state[k], dtype=np.float64) for k in state}
    t = s["t"]
    E = stored_energy(s, v)
    F_df = damper_force_array(s["d_f_dot"], v.c_f, v.c_f_comp, v.damper_asymmetric)
    F_dr = damper_force_array(s["d_r_dot"], v.c_r, v.c_r_comp, v.damper_asymmetric)
    p_damp = F_df * s["d_f_dot"] + F_dr * s["d_r_dot"]
    rel_f = s["z_f_dot"] - s["z_rf_dot"]
    rel_r = s["z_r_dot"] - s["z_rr_dot"]
    p_tyre = v.c_tf * rel_f**2 + v.c_tr * rel_r**2
    F_tf = v.k_tf * (s["z_f"] - s["z_rf"]) + v.c_tf * rel_f
    F_tr = v.k_tr * (s["z_r"] - s["z_rr"]) + v.c_tr * rel_r
    p_road = -(F_tf * s["z_rf_dot"] + F_tr * s["z_rr_dot"])
    power = power_arrays(s, v)
    W_act = power["e_act"]
    W_act_abs = power["e_consumed"] + power["e_regen"]
    W_damp = _cumtrapz(t, p_damp)
    W_tyre = _cumtrapz(t, p_tyre)
    W_road = _cumtrapz(t, p_road)
    W_road_abs = _cumtrapz(t, np.abs(p_road))
    W_payload = payload_energy(s, v)
    return {
        "t": t,
        "E": E,
        "W_act": W_act,
        "W_damp": W_damp,
        "W_tyre_damp": W_tyre,
        "W_road": W_road,
        "W_payload": W_payload,
        "W_gross": W_act_abs + W_damp + W_tyre + W_road_abs + np.abs(W_payload),
        "residual": E - E[0] - (W_act - W_damp - W_tyre + W_road + W_payload),
    }


# ----------------------------------------------------------------------------------------------
# all metrics of a run
# ----------------------------------------------------------------------------------------------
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
    if STATE.name not in topics:
        raise ValueError(f"run has no {STATE.name} topic")
    st = {k: np.asarray(v, dtype=np.float64) for k, v in topics[STATE.name].items()}
    missing = [f for f in STATE.fields if f not in st]
    if missing:
        raise ValueError(f"{STATE.name} lacks fields {missing}")
    if st["t"].size < 2:
        raise ValueError(f"{STATE.name} has {st['t'].size} samples; at least 2 are needed")
    v = params.vehicle
    t = st["t"]
    fs = (t.size - 1) / (t[-1] - t[0])
    out: dict[str, Metric] = {}

    out["duration"] = _m(t[-1] - t[0], "s", "recorded duration (first to last state sample)")
    out["samples"] = _m(t.size, "", "number of state samples")
    out["hil_command_age_max"] = _m(
        peak(st["command_age"]),
        "s",
        "largest age of the applied command at a plant step (realtime runs; 0 in lockstep)",
    )
    out["hil_passive_fallback_share"] = _m(
        float(np.mean(st["passive_fallback"] != 0.0)),
        "",
        "share of plant steps run passive because the command was stale",
    )
    # ride comfort
    out["body_disp_peak"] = _m(peak(st["z_c"]), "m", "peak |z_c| (body heave)")
    out["body_disp_rms"] = _m(rms(st["z_c"]), "m", "RMS body heave z_c")
    out["body_acc_rms"] = _m(rms(st["z_c_ddot"]), "m/s^2", "RMS body heave acceleration")
    out["body_acc_peak"] = _m(peak(st["z_c_ddot"]), "m/s^2", "peak |body heave acceleration|")
    out["body_acc_weighted_rms"] = _m(
        weighted_rms(st["z_c_ddot"], fs), "m/s^2", "ISO 2631-1 W_k frequency-weighted RMS heave acceleration a_w"
    )
    out["body_jerk_rms"] = _m(jerk_rms(t, st["z_c_ddot"]), "m/s^3", "RMS heave jerk (jitter of the acceleration)")
    after = t >= t[0] + params.controller.T_r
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
    # wheels, travel, road holding
    M_t = body_inertia(st, v)[0]
    for side, name in (("f", "front"), ("r", "rear")):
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
    # actuators
    for side, name in (("f", "front"), ("r", "rear")):
        u = st[f"u_{side}"]
        out[f"u_peak_{name}"] = _m(peak(u), "N", f"peak |u_{side}| (applied {name} actuator force)")
        out[f"u_rms_{name}"] = _m(rms(u), "N", f"RMS u_{side}")
        out[f"u_saturated_share_{name}"] = _m(
            float(np.mean(np.abs(u) >= v.u_max * (1.0 - 1e-9))), "", f"share of samples with |u_{side}| at u_max"
        )
    # controller: tracking errors and estimates
    cs_topic = topics.get(CONTROLLER_STATE.name)
    cs = {k: np.asarray(a, dtype=np.float64) for k, a in cs_topic.items()} if cs_topic else {}
    adaptive = params.controller.algorithm in ADAPTIVE_ALGORITHMS if estimates is None else estimates
    for field, label, unit in (("e_1", "heave", "m"), ("e_3", "pitch", "rad")):
        e = cs.get(field, np.empty(0))
        out[f"tracking_error_{label}_peak"] = _m(peak(e), unit, f"peak |{field}| ({label} tracking error)")
        out[f"tracking_error_{label}_rms"] = _m(rms(e), unit, f"RMS {field}")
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
    # energy (MODEL section 7), recomputed from the state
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
    for side, name in (("f", "front"), ("r", "rear")):
        out[f"energy_paper_{name}"] = _m(
            pw[f"e_paper_{side}"][-1],
            "J",
            f"seed paper's formula (eq. 86-87): int (F_d{side} + u_{side})(z_c_dot - z_{side}_dot) dt",
        )
        out[f"power_paper_avg_{name}"] = _m(
            pw[f"p_paper_avg_{side}"][-1], "W", f"seed paper's average power (eq. 88-89), {name}"
        )
    pt = topics.get(POWER.name)
    if pt is not None and "e_act" in pt and np.asarray(pt["e_act"]).size:
        out["energy_act_net_recorded"] = _m(
            float(np.asarray(pt["e_act"])[-1]), "J", "net actuator energy as recorded on /halfcar/power"
        )
    # energy balance (MODEL section 3)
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
