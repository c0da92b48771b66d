"""Allocation between channel inputs and corner actuators (MODEL.md section 5, seed eqs. 50-51)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from halfcar_ros.core.allocation import allocate, channel_inputs, saturate

finite = st.floats(min_value=-1.0e6, max_value=1.0e6, allow_nan=False, allow_infinity=False)
arm = st.floats(min_value=0.05, max_value=5.0, allow_nan=False)


def test_round_trip_is_exact_in_rational_arithmetic() -> None:
    # The formulas are linear and exact inverses: with rationals there is no rounding at all.
    a, b = Fraction(8, 5), Fraction(17, 10)  # the seed's 1.6 m and 1.7 m
    for u_1, u_2 in ((Fraction(1234), Fraction(-567)), (Fraction(-1, 3), Fraction(22, 7)), (Fraction(0), Fraction(1))):
        u_f, u_r = allocate(u_1, u_2, a, b)  # type: ignore[arg-type]
        assert channel_inputs(u_f, u_r, a, b) == (u_1, u_2)  # type: ignore[arg-type]
        assert allocate(*channel_inputs(u_f, u_r, a, b), a, b) == (u_f, u_r)  # type: ignore[arg-type, misc]


def test_seed_formula_by_hand() -> None:
    # u_1 = 3300 N of heave only, a = 1.6, b = 1.7: the front (nearer the CG) carries b/(a+b).
    u_f, u_r = allocate(3300.0, 0.0, 1.6, 1.7)
    assert math.isclose(u_f, 1700.0, rel_tol=1e-15) and math.isclose(u_r, 1600.0, rel_tol=1e-15)
    # pure moment: equal and opposite corner forces, u_2 / (a + b)
    u_f, u_r = allocate(0.0, 330.0, 1.6, 1.7)
    assert math.isclose(u_f, 100.0, rel_tol=1e-15) and math.isclose(u_r, -100.0, rel_tol=1e-15)


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(u_1=finite, u_2=finite, a=arm, b=arm)
def test_round_trip_floats_property(u_1: float, u_2: float, a: float, b: float) -> None:
    u_f, u_r = allocate(u_1, u_2, a, b)
    v_1, v_2 = channel_inputs(u_f, u_r, a, b)
    scale = abs(u_1) + abs(u_2) + 1.0
    assert abs(v_1 - u_1) <= 1e-12 * scale * (1.0 + max(a, b) / min(a, b))
    assert abs(v_2 - u_2) <= 1e-12 * scale * (1.0 + max(a, b) / min(a, b)) * max(a, b, 1.0)
    # against an independent solve of [[1, 1], [a, -b]] [u_f, u_r] = [u_1, u_2]
    ref = np.linalg.solve(np.array([[1.0, 1.0], [a, -b]]), np.array([u_1, u_2]))
    assert np.allclose((u_f, u_r), ref, rtol=1e-10, atol=1e-10 * scale)


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(u_f=finite, u_r=finite, a=arm, b=arm)
def test_corner_round_trip_property(u_f: float, u_r: float, a: float, b: float) -> None:
    w_f, w_r = allocate(*channel_inputs(u_f, u_r, a, b), a, b)
    scale = (abs(u_f) + abs(u_r) + 1.0) * (1.0 + max(a, b) / min(a, b))
    assert abs(w_f - u_f) <= 1e-12 * scale and abs(w_r - u_r) <= 1e-12 * scale


def test_saturate() -> None:
    assert saturate(2500.0, 3000.0) == 2500.0
    assert saturate(3000.0, 3000.0) == 3000.0
    assert saturate(3000.5, 3000.0) == 3000.0
    assert saturate(-1e9, 3000.0) == -3000.0
    assert saturate(math.inf, 3000.0) == 3000.0
    assert saturate(-math.inf, 3000.0) == -3000.0
    assert saturate(math.nan, 3000.0) == 0.0
