"""Finite-time reference trajectory (MODEL.md section 6, seed eq. 90)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from halfcar_ros.core.trajectory import QuarticReference, reference

q0s = st.floats(min_value=-0.3, max_value=0.3, allow_nan=False)
v0s = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)
trs = st.floats(min_value=0.05, max_value=10.0, allow_nan=False)


def _independent_quartic(q_0: float, v_0: float, T_r: float) -> np.ndarray:
    """Coefficients a_0..a_4 solved from the five conditions (value, slope at 0; value, slope, curvature at T_r)."""
    T = T_r
    A = np.array(
        [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, 0.0],
            [1.0, T, T**2, T**3, T**4],
            [0.0, 1.0, 2 * T, 3 * T**2, 4 * T**3],
            [0.0, 0.0, 2.0, 6 * T, 12 * T**2],
        ]
    )
    return np.linalg.solve(A, np.array([q_0, v_0, 0.0, 0.0, 0.0]))


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(q_0=q0s, v_0=v0s, T_r=trs)
def test_boundary_conditions(q_0: float, v_0: float, T_r: float) -> None:
    ref = QuarticReference(q_0, v_0, T_r)
    q, qd, qdd = ref.evaluate(0.0)
    scale = abs(q_0) + abs(v_0) * T_r + 1e-12
    assert q == pytest.approx(q_0, abs=1e-14 * scale)
    assert qd == pytest.approx(v_0, abs=1e-13 * scale / T_r)
    # just before T_r everything vanishes continuously (triple root), at and after T_r exactly 0
    q, qd, qdd = ref.evaluate(T_r * (1 - 1e-9))
    assert abs(q) < 1e-20 + 1e-24 * scale and abs(qd) < 1e-14 * scale / T_r and abs(qdd) < 1e-7 * scale / T_r**2
    for t in (T_r, T_r * 1.0000001, 2 * T_r, 1e6):
        assert ref.evaluate(t) == (0.0, 0.0, 0.0)


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(q_0=q0s, v_0=v0s, T_r=trs)
def test_matches_independently_solved_quartic(q_0: float, v_0: float, T_r: float) -> None:
    coeffs = _independent_quartic(q_0, v_0, T_r)
    poly = np.polynomial.Polynomial(coeffs)
    assert np.allclose(QuarticReference(q_0, v_0, T_r).coefficients(), coeffs, rtol=1e-9, atol=1e-12)
    scale = abs(q_0) + abs(v_0) * T_r + 1e-9
    for t in np.linspace(0.0, T_r, 23, endpoint=False):
        q, qd, qdd = reference(q_0, 3 * q_0 + v_0 * T_r, T_r, float(t))
        assert q == pytest.approx(poly(t), abs=1e-10 * scale)
        assert qd == pytest.approx(poly.deriv(1)(t), abs=1e-10 * scale / T_r)
        assert qdd == pytest.approx(poly.deriv(2)(t), abs=1e-9 * scale / T_r**2)


def test_derivatives_by_finite_differences() -> None:
    ref = QuarticReference(0.02, -0.1, 1.5)
    h = 1e-5
    for t in np.linspace(0.01, 1.49, 37):
        q_p, qd_p, _ = ref.evaluate(float(t) + h)
        q_m, qd_m, _ = ref.evaluate(float(t) - h)
        _, qd, qdd = ref.evaluate(float(t))
        assert qd == pytest.approx((q_p - q_m) / (2 * h), rel=1e-7, abs=1e-9)
        assert qdd == pytest.approx((qd_p - qd_m) / (2 * h), rel=1e-7, abs=1e-8)


def test_seed_values() -> None:
    # z_c(0) = 0.02 m, at rest, T_r = 1.5 s: q_d_ddot(0) = -12 q_0 / T_r^2 (from 1 - 6 s^2 + 8 s^3 - 3 s^4)
    q, qd, qdd = QuarticReference(0.02, 0.0, 1.5).evaluate(0.0)
    assert (q, qd) == (0.02, 0.0)
    assert qdd == pytest.approx(-12 * 0.02 / 1.5**2, rel=1e-14)
    assert QuarticReference(0.02, 0.0, 1.5).evaluate(0.75)[0] == pytest.approx(0.02 * (1 - 6 / 4 + 8 / 8 - 3 / 16))


def test_negative_time_is_the_start_and_bad_T_r_rejected() -> None:
    ref = QuarticReference(0.01, 0.3, 2.0)
    assert ref.evaluate(-1.0) == ref.evaluate(0.0)
    with pytest.raises(ValueError):
        QuarticReference(0.0, 0.0, 0.0)
