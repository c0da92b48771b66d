"""The road inside a step: the cubic Hermite polynomial through a ROAD row's two ends.

A ROAD row (:mod:`halfcar_ros.topics`) carries the road's value and rate at t_k and at t_(k+1);
the plant integrates over the step with the road between them taken as the cubic Hermite
polynomial that matches both (exact for a cubic road).  :func:`hermite_weights` are its basis
weights, which the plant's generated RK4 step evaluates at its stage times.
"""

from __future__ import annotations

from collections.abc import Sequence


def hermite_weights(s: float) -> tuple[float, float, float, float, float, float, float, float]:
    """Cubic Hermite basis on the unit interval at ``s``: value and d/ds weights of (y0, y1, m0, m1)."""
    s2 = s * s
    s3 = s2 * s
    return (
        2.0 * s3 - 3.0 * s2 + 1.0,  # h00
        -2.0 * s3 + 3.0 * s2,  # h01
        s3 - 2.0 * s2 + s,  # h10
        s3 - s2,  # h11
        6.0 * s2 - 6.0 * s,  # h00'
        -6.0 * s2 + 6.0 * s,  # h01'
        3.0 * s2 - 4.0 * s + 1.0,  # h10'
        3.0 * s2 - 2.0 * s,  # h11'
    )


def hermite_road(road_row: Sequence[float], s: float, h: float) -> tuple[float, float, float, float]:
    """Road4 at the fraction ``s`` in [0, 1] of step k from a ROAD row (values + rates at both ends).

    The cubic Hermite polynomial matches value and rate at t_k and t_k + h; its error is
    ``f''''(xi)/24 (t - t_k)^2 (t - t_k - h)^2`` in value (at most ``h^4 max|f''''| / 384``, at mid-step).
    """
    _, _, zf0, zr0, vf0, vr0, zf1, zr1, vf1, vr1 = (float(v) for v in road_row)
    h00, h01, h10, h11, d00, d01, d10, d11 = hermite_weights(s)
    return (
        h00 * zf0 + h01 * zf1 + h * (h10 * vf0 + h11 * vf1),
        h00 * zr0 + h01 * zr1 + h * (h10 * vr0 + h11 * vr1),
        (d00 * zf0 + d01 * zf1) / h + d10 * vf0 + d11 * vf1,
        (d00 * zr0 + d01 * zr1) / h + d10 * vr0 + d11 * vr1,
    )
