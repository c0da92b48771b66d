"""Finite-time reference trajectory (MODEL.md section 6, seed eq. 90).

The seed prescribes a quartic ``x_d(t) = a_0 + a_1 t + a_2 t^2 + a_3 t^3 + a_4 t^4`` for
``t < T_r`` and 0 afterwards, without its coefficients.  The five conditions fixing them are: it
starts at the measured state (``q_d(0) = q_0``, ``q_d_dot(0) = v_0``) and reaches rest at ``T_r``
with value, slope and curvature 0 (so that it joins the zero tail twice continuously
differentiably and the control law, which uses ``q_d_ddot``, sees no jump).  With ``s = t/T_r``
the quartic with a triple root at ``s = 1`` is::

    q_d(t)     = (1 - s)^3 (q_0 + c s),                 c = 3 q_0 + v_0 T_r
    q_d_dot    = (1 - s)^2 (c (1 - s) - 3 (q_0 + c s)) / T_r
    q_d_ddot   = (1 - s) (6 (q_0 + c s) - 6 c (1 - s)) / T_r^2

(check: ``d/ds [(1-s)^3 (q_0 + c s)] = -3 (1-s)^2 (q_0 + c s) + (1-s)^3 c``, which is
``c - 3 q_0 = v_0 T_r`` at ``s = 0``; differentiating again gives
``6 (1-s)(q_0 + c s) - 6 (1-s)^2 c``).  Time ``t`` is measured from the first control step.
Units follow ``q``: m for heave, rad for pitch.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class QuarticReference:
    """Quartic from ``(q_0, v_0)`` at ``t = 0`` to rest at ``t = T_r`` [s], identically 0 afterwards."""

    q_0: float
    v_0: float
    T_r: float

    def __post_init__(self) -> None:
        if not self.T_r > 0.0:
            raise ValueError(f"T_r must be positive, got {self.T_r}")

    @property
    def c(self) -> float:
        """Linear coefficient of the second factor, ``3 q_0 + v_0 T_r``."""
        return 3.0 * self.q_0 + self.v_0 * self.T_r

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """``(q_d, q_d_dot, q_d_ddot)`` at time ``t`` [s] after the start (``t < 0`` is treated as 0)."""
        return reference(self.q_0, self.c, self.T_r, t)

    def coefficients(self) -> tuple[float, float, float, float, float]:
        """The seed's ``a_0 .. a_4`` of eq. 90 (``q_d = sum a_i t^i`` for ``t < T_r``)."""
        q0, c, T = self.q_0, self.c, self.T_r
        # (1 - s)^3 (q0 + c s) = q0 + (c - 3 q0) s + (3 q0 - 3 c) s^2 + (3 c - q0) s^3 - c s^4
        return (q0, (c - 3.0 * q0) / T, (3.0 * q0 - 3.0 * c) / T**2, (3.0 * c - q0) / T**3, -c / T**4)


def reference(q_0: float, c: float, T_r: float, t: float) -> tuple[float, float, float]:
    """Hot-path form of :meth:`QuarticReference.evaluate`: ``c = 3 q_0 + v_0 T_r`` precomputed."""
    if t >= T_r:
        return 0.0, 0.0, 0.0
    if t < 0.0:
        t = 0.0
    s = t / T_r
    r = 1.0 - s
    g = q_0 + c * s
    r2 = r * r
    return r2 * r * g, r2 * (c * r - 3.0 * g) / T_r, r * (6.0 * g - 6.0 * c * r) / (T_r * T_r)
