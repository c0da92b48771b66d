"""Actuator power and energy (MODEL.md section 7), per step and over whole runs.

Two forms of one set of formulas: :class:`PowerMonitor` (the ``power_monitor`` node's logic and the
offline loop's) turns one ``/halfcar/state`` row into one ``/halfcar/power`` row in plain Python
floats; :func:`power_arrays` computes the same fields for a whole run at once (numpy), for the
analysis.  Both call the same per-interval formulas (:func:`split_trapezoid`,
:func:`damper_force`); a test checks that they agree to round-off.  The fields are those of
``topics.POWER`` (doc/topics.md).

Each interval is integrated with the force that was actually held over it (the ``u`` of state
row k is the command of [t_(k-1), t_k]), and consumed and regenerable energy are split exactly
at the power's zero crossing, so ``e_consumed - e_regen == e_act`` to round-off: MODEL.md
section 11.  The step length comes from the rows' own ``t``, so uneven realtime sampling
integrates correctly.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence

import numpy as np

from halfcar_ros.core.params import Params, VehicleParams
from halfcar_ros.topics import POWER, STATE, FloatArray

__all__ = [
    "PowerMonitor",
    "damper_force",
    "damper_force_array",
    "power_arrays",
    "split_trapezoid",
    "split_trapezoid_array",
]


def damper_force(v: float, c_ext: float, c_comp: float, asymmetric: bool) -> float:
    """Damper force [N] at travel rate ``v`` [m/s] (MODEL.md section 2): ``c_ext v``, or ``c_comp v`` for ``v <= 0``."""
    if asymmetric and v <= 0.0:
        return c_comp * v
    return c_ext * v


def damper_force_array(v: FloatArray, c_ext: float, c_comp: float, asymmetric: bool) -> FloatArray:
    """Vectorised :func:`damper_force`."""
    v = np.asarray(v, dtype=np.float64)
    if not asymmetric:
        return c_ext * v
    return np.where(v > 0.0, c_ext, c_comp) * v


def split_trapezoid(p0: float, p1: float, h: float) -> tuple[float, float, float]:
    """Integral over an interval of length ``h`` of the line from ``p0`` to ``p1``: (net, positive, negative part).

    The positive and negative parts (both >= 0) split the line exactly at its zero crossing, so
    ``pos - neg == net`` in exact arithmetic.
    """
    net = 0.5 * h * (p0 + p1)
    if p0 >= 0.0 and p1 >= 0.0:
        return net, net, 0.0
    if p0 <= 0.0 and p1 <= 0.0:
        return net, 0.0, -net
    s = p0 / (p0 - p1)  # fraction of the interval before the crossing, in (0, 1)
    if p0 > 0.0:
        return net, 0.5 * h * s * p0, -0.5 * h * (1.0 - s) * p1
    return net, 0.5 * h * (1.0 - s) * p1, -0.5 * h * s * p0


def split_trapezoid_array(p0: FloatArray, p1: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Vectorised :func:`split_trapezoid` over intervals: (net, positive, negative) per interval."""
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    net = 0.5 * h * (p0 + p1)
    both_pos = (p0 >= 0.0) & (p1 >= 0.0)
    both_neg = (p0 <= 0.0) & (p1 <= 0.0) & ~both_pos
    cross = ~(both_pos | both_neg)
    denom = np.where(cross, p0 - p1, 1.0)
    s = np.where(cross, p0 / denom, 0.0)
    first = 0.5 * h * s * p0  # signed area before the crossing
    second = 0.5 * h * (1.0 - s) * p1  # signed area after it
    pos = np.where(both_pos, net, 0.0) + np.where(cross, np.maximum(first, 0.0) + np.maximum(second, 0.0), 0.0)
    neg = np.where(both_neg, -net, 0.0) + np.where(cross, np.maximum(-first, 0.0) + np.maximum(-second, 0.0), 0.0)
    return net, pos, neg


_PICK = operator.itemgetter(
    *(STATE.index(name) for name in ("t", "k", "z_c_dot", "z_f_dot", "z_r_dot", "d_f_dot", "d_r_dot", "u_f", "u_r"))
)


class PowerMonitor:
    """Running power and energy of a run, one ``/halfcar/state`` row at a time (see the module docstring)."""

    def __init__(self, params: Params | VehicleParams) -> None:
        vehicle = params.vehicle if isinstance(params, Params) else params
        self._c_f = float(vehicle.c_f)
        self._c_r = float(vehicle.c_r)
        self._c_f_comp = float(vehicle.c_f_comp)
        self._c_r_comp = float(vehicle.c_r_comp)
        self._asym = bool(vehicle.damper_asymmetric)
        self.reset()

    def reset(self) -> None:
        """Forget the run: the next row is the first sample (energies 0)."""
        self._t0: float | None = None
        self._prev: tuple[float, float, float, float, float, float, float] | None = None
        self.e_act = 0.0
        self.e_consumed = 0.0
        self.e_regen = 0.0
        self.e_paper_f = 0.0
        self.e_paper_r = 0.0
        self.u_sq_integral = 0.0

    def update(self, state_row: Sequence[float] | FloatArray) -> FloatArray:
        """Consume state row ``k`` and return power row ``k`` (fields of ``topics.POWER``)."""
        row = state_row.tolist() if isinstance(state_row, np.ndarray) else list(state_row)
        return np.array(self.update_values(row))

    def update_values(self, row: Sequence[float]) -> list[float]:
        """:meth:`update` on plain Python floats (the offline loop's hot path)."""
        t, k, z_c_dot, z_f_dot, z_r_dot, d_f_dot, d_r_dot, u_f, u_r = _PICK(row)
        t = float(t)
        v_f = z_c_dot - z_f_dot
        v_r = z_c_dot - z_r_dot
        if self._asym:
            F_df = damper_force(d_f_dot, self._c_f, self._c_f_comp, True)
            F_dr = damper_force(d_r_dot, self._c_r, self._c_r_comp, True)
        else:
            F_df = self._c_f * d_f_dot
            F_dr = self._c_r * d_r_dot
        p_act = u_f * d_f_dot + u_r * d_r_dot
        p_paper_f = (F_df + u_f) * v_f
        p_paper_r = (F_dr + u_r) * v_r
        if self._prev is None or self._t0 is None:
            self._t0 = t
        else:
            t_prev, dfd0, drd0, fdf0, fdr0, vf0, vr0 = self._prev
            h = t - t_prev
            net, pos, neg = split_trapezoid(u_f * dfd0 + u_r * drd0, p_act, h)
            self.e_act += net
            self.e_consumed += pos
            self.e_regen += neg
            self.e_paper_f += 0.5 * h * ((fdf0 + u_f) * vf0 + p_paper_f)
            self.e_paper_r += 0.5 * h * ((fdr0 + u_r) * vr0 + p_paper_r)
            self.u_sq_integral += (u_f * u_f + u_r * u_r) * h
        self._prev = (t, d_f_dot, d_r_dot, F_df, F_dr, v_f, v_r)
        elapsed = t - self._t0
        if elapsed > 0.0:
            p_avg = self.e_act / elapsed
            p_avg_f = self.e_paper_f / elapsed
            p_avg_r = self.e_paper_r / elapsed
        else:
            p_avg, p_avg_f, p_avg_r = p_act, p_paper_f, p_paper_r
        return [
            t,
            k,
            p_act,
            self.e_act,
            self.e_consumed,
            self.e_regen,
            p_paper_f,
            p_paper_r,
            p_avg,
            self.e_paper_f,
            self.e_paper_r,
            p_avg_f,
            p_avg_r,
            self.u_sq_integral,
        ]


def power_arrays(state: dict[str, FloatArray], params: Params | VehicleParams) -> dict[str, FloatArray]:
    """Every ``topics.POWER`` field for a whole run, from its state fields ``{name: (n,) array}``.

    The same formulas as :meth:`PowerMonitor.update` row by row (same result to round-off).
    """
    vehicle = params.vehicle if isinstance(params, Params) else params
    t = np.asarray(state["t"], dtype=np.float64)
    if t.size == 0:
        return {name: np.empty(0, dtype=np.float64) for name in POWER.fields}
    d_f_dot = np.asarray(state["d_f_dot"], dtype=np.float64)
    d_r_dot = np.asarray(state["d_r_dot"], dtype=np.float64)
    u_f = np.asarray(state["u_f"], dtype=np.float64)
    u_r = np.asarray(state["u_r"], dtype=np.float64)
    z_c_dot = np.asarray(state["z_c_dot"], dtype=np.float64)
    v_f = z_c_dot - np.asarray(state["z_f_dot"], dtype=np.float64)
    v_r = z_c_dot - np.asarray(state["z_r_dot"], dtype=np.float64)
    asym = bool(vehicle.damper_asymmetric)
    F_df = damper_force_array(d_f_dot, vehicle.c_f, vehicle.c_f_comp, asym)
    F_dr = damper_force_array(d_r_dot, vehicle.c_r, vehicle.c_r_comp, asym)
    p_act = u_f * d_f_dot + u_r * d_r_dot
    p_paper_f = (F_df + u_f) * v_f
    p_paper_r = (F_dr + u_r) * v_r
    h = np.diff(t)
    uf1, ur1 = u_f[1:], u_r[1:]  # the force held over each interval
    net, pos, neg = split_trapezoid_array(uf1 * d_f_dot[:-1] + ur1 * d_r_dot[:-1], p_act[1:], h)

    def cumulative(increments: FloatArray) -> FloatArray:
        return np.concatenate(([0.0], np.cumsum(increments)))

    e_act = cumulative(net)
    e_paper_f = cumulative(0.5 * h * ((F_df[:-1] + uf1) * v_f[:-1] + p_paper_f[1:]))
    e_paper_r = cumulative(0.5 * h * ((F_dr[:-1] + ur1) * v_r[:-1] + p_paper_r[1:]))
    elapsed = t - t[0]
    safe = np.where(elapsed > 0.0, elapsed, 1.0)

    def average(energy: FloatArray, instantaneous: FloatArray) -> FloatArray:
        return np.where(elapsed > 0.0, energy / safe, instantaneous)

    out = {
        "t": t,
        "k": np.asarray(state["k"], dtype=np.float64),
        "p_act": p_act,
        "e_act": e_act,
        "e_consumed": cumulative(pos),
        "e_regen": cumulative(neg),
        "p_paper_f": p_paper_f,
        "p_paper_r": p_paper_r,
        "p_act_avg": average(e_act, p_act),
        "e_paper_f": e_paper_f,
        "e_paper_r": e_paper_r,
        "p_paper_avg_f": average(e_paper_f, p_paper_f),
        "p_paper_avg_r": average(e_paper_r, p_paper_r),
        "u_sq_integral": cumulative((uf1 * uf1 + ur1 * ur1) * h),
    }
    assert tuple(out) == POWER.fields
    return out
