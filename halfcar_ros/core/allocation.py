"""Allocation between the channel inputs (heave force, pitch moment) and the corner actuators.

MODEL.md section 5 (seed eqs. 14 and 50-51, front/rear naming made consistent)::

    u_1 = u_f + u_r                    heave force            [N]
    u_2 = a u_f - b u_r                pitch moment           [N m]
    u_f = (b u_1 + u_2) / (a + b)      front actuator force   [N]
    u_r = (a u_1 - u_2) / (a + b)      rear actuator force    [N]

``a``, ``b`` [m] are the distances from the centre of gravity to the front and rear axle.  The
two maps are inverse to each other (the matrix [[1, 1], [a, -b]] has determinant -(a + b) != 0).
Actuator forces are positive when they push the body up and the wheel down.

Plain arithmetic only (no float literals), so the functions are exact for rationals too; the
controller's hot path inlines the same formulas.
"""

from __future__ import annotations


def allocate(u_1: float, u_2: float, a: float, b: float) -> tuple[float, float]:
    """Corner forces ``(u_f, u_r)`` [N] producing heave force ``u_1`` [N] and pitch moment ``u_2`` [N m]."""
    ab = a + b
    return (b * u_1 + u_2) / ab, (a * u_1 - u_2) / ab


def channel_inputs(u_f: float, u_r: float, a: float, b: float) -> tuple[float, float]:
    """Heave force ``u_1 = u_f + u_r`` [N] and pitch moment ``u_2 = a u_f - b u_r`` [N m]."""
    return u_f + u_r, a * u_f - b * u_r


def saturate(u: float, u_max: float) -> float:
    """``u`` clipped to ``[-u_max, u_max]``; a non-finite ``u`` (NaN) gives 0 (the passive fallback).

    ``+inf``/``-inf`` clip to the limits like any other out-of-range value.
    """
    if -u_max <= u <= u_max:
        return u
    if u > u_max:
        return u_max
    if u < -u_max:
        return -u_max
    return 0.0
