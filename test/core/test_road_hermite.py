"""The road inside a step: the Hermite polynomial of a ROAD row against exact roads, fourth order in h."""

from __future__ import annotations

import math

import numpy as np
import pytest

from halfcar_ros.core.params import Params, defaults
from halfcar_ros.core.road_hermite import hermite_road, hermite_weights
from halfcar_ros.core.roads import make_road


def params(**values: object) -> Params:
    return defaults().with_values(**values)  # type: ignore[arg-type]


def bump_params(**extra: object) -> Params:
    values: dict[str, object] = {"road.type": "bump", "sim.duration": 3.0}
    values.update(extra)
    return params(**values)


def test_hermite_midstep_error_sine() -> None:
    """Cubic Hermite mid-step value from a ROAD row vs the exact seed sine: <= h^4 max|z''''|/384."""
    road = make_road(params(**{"road.rear_delay": False}))
    w = 10 * math.pi
    for dt in (1e-3, 2e-3):
        worst = max(abs(hermite_road(road.row(k, dt), 0.5, dt)[0] - road.sample((k + 0.5) * dt)[0]) for k in range(300))
        bound = 0.03 * w**4 * dt**4 / 384
        assert 0.5 * bound < worst <= bound * 1.0001


def test_hermite_midstep_error_is_fourth_order() -> None:
    """Mid-step value of the plant's Hermite road vs the exact bump: within h^4 max|z''''|/384, and 16x
    smaller when h halves."""
    p = bump_params()
    road = make_road(p)
    A, L, V = p.road.bump_height, p.road.bump_length, p.road.speed
    w = 2 * math.pi * V / L
    bound_coeff = 0.5 * A * w**4 / 384
    errs = []
    for dt in (1e-3, 5e-4):
        k = np.arange(round(0.5 / dt), round(0.75 / dt))  # steps on the bump (front)
        worst = 0.0
        for kk in k[::7]:
            mid = hermite_road(road.row(int(kk), dt), 0.5, dt)
            exact = road.sample((kk + 0.5) * dt)
            worst = max(worst, abs(mid[0] - exact[0]))
        assert worst <= bound_coeff * dt**4 * 1.0001
        errs.append(worst)
    assert errs[0] / errs[1] == pytest.approx(16.0, rel=0.05)


def test_the_weights_reproduce_any_cubic_exactly() -> None:
    """Values and rates at both ends of a cubic determine it: the weights give it back at every s."""
    c0, c1, c2, c3, h = 0.01, -0.3, 2.0, -7.0, 0.004

    def f(t: float) -> float:
        return c0 + c1 * t + c2 * t**2 + c3 * t**3

    def df(t: float) -> float:
        return c1 + 2 * c2 * t + 3 * c3 * t**2

    row = [0.0, 0.0, f(0.0), 2 * f(0.0), df(0.0), 2 * df(0.0), f(h), 2 * f(h), df(h), 2 * df(h)]
    for s in np.linspace(0.0, 1.0, 11):
        zf, zr, vf, vr = hermite_road(row, float(s), h)
        assert zf == pytest.approx(f(s * h), abs=1e-15) and zr == pytest.approx(2 * f(s * h), abs=1e-15)
        assert vf == pytest.approx(df(s * h), rel=1e-12) and vr == pytest.approx(2 * df(s * h), rel=1e-12)
    assert hermite_weights(0.0)[:4] == (1.0, 0.0, 0.0, 0.0) and hermite_weights(1.0)[:4] == (0.0, 1.0, 0.0, 0.0)
