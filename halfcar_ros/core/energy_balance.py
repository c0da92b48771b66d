"""Where a run's energy went, from its sampled state (MODEL.md sections 3 and 3a).

The stored mechanical energy, the running work of the actuators, dampers, tyres and road, the
kinetic energy a payload step brings in, and the residual of the balance (sampled-data
integration, MODEL.md section 12).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from halfcar_ros.core.params import VehicleParams
from halfcar_ros.core.power import damper_force_array, power_arrays
from halfcar_ros.topics import STATE, FloatArray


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
