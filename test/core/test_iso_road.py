"""The ISO 8608 road against its PSD G_d(n), its classes, seeds and fade-in, and its fast grid sum."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import welch

from halfcar_ros.core.iso_road import ISO_GD_N0, IsoRoad
from halfcar_ros.core.params import Params, defaults
from halfcar_ros.core.roads import make_road


def params(**values: object) -> Params:
    return defaults().with_values(**values)  # type: ignore[arg-type]


def test_iso_class_c_psd_within_20_percent() -> None:
    """Welch PSD (Hann, 4096-point = 205 m segments, 50 % overlap) of 2 km of the synthesised class C
    profile sampled every 5 cm, averaged over the Welch bins of each of 16 log-spaced bands over
    0.05..2 cycles/m (averaging in bands beats the variance of single bins), vs G_d(n)."""
    road = make_road(params(**{"road.type": "iso8608", "road.iso_class": "C"}))
    assert isinstance(road, IsoRoad)
    dx = 0.05
    x = np.arange(0.0, 2000.0, dx)
    h = road.height(x)
    n, psd = welch(h, fs=1.0 / dx, nperseg=4096)
    edges = np.geomspace(0.05, 2.0, 17)
    ratios = []
    for lo, hi in itertools_pairs(edges):
        sel = (n >= lo) & (n < hi)
        ratios.append(psd[sel].mean() / (256e-6 * (n[sel] / 0.1) ** -2.0).mean())
    print(f"ISO C PSD / G_d per band: min {min(ratios):.3f} max {max(ratios):.3f}")
    assert all(0.8 <= r <= 1.2 for r in ratios), ratios
    # the synthesis itself: variance = integral of G_d over [n_min, n_max]
    expected_var = 256e-6 * 0.1**2 * (1 / 0.011 - 1 / 2.83)
    assert float(np.sum(road.amplitude**2) / 2) == pytest.approx(expected_var, rel=1e-12)


def itertools_pairs(edges: np.ndarray) -> list[tuple[float, float]]:
    return list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))


def test_iso_classes_scale_by_four() -> None:
    x = np.linspace(0.0, 300.0, 3001)
    base = IsoRoad("A", 7, 0.011, 2.83, 100, 20.0, 0.0).height(x)
    for i, cls in enumerate("ABCDEFGH"):
        h = IsoRoad(cls, 7, 0.011, 2.83, 100, 20.0, 0.0).height(x)
        np.testing.assert_allclose(h, base * 2.0**i, rtol=1e-12, atol=1e-18)
        assert ISO_GD_N0[cls] == pytest.approx(16e-6 * 4.0**i)


def test_iso_seed_reproducible_and_distinct() -> None:
    p = params(**{"road.type": "iso8608", "road.iso_seed": 42})
    t = np.linspace(0.0, 5.0, 1001)
    a = make_road(p).sample(t)
    b = make_road(p).sample(t)
    c = make_road(p.with_values(**{"road.iso_seed": 43})).sample(t)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a[0] - c[0])) > 1e-3


def test_iso_fade_in_starts_level_and_rate_is_derivative() -> None:
    p = params(**{"road.type": "iso8608", "road.rear_delay": False})
    road = make_road(p)
    assert isinstance(road, IsoRoad)
    z0 = road.sample(0.0)
    assert z0[0] == 0.0 and z0[2] == 0.0
    t = np.linspace(0.0, 0.3, 30001)
    z, _, zd, _ = road.sample(t)
    dt = t[1] - t[0]
    np.testing.assert_allclose(zd[1:-1], (z[2:] - z[:-2]) / (2 * dt), atol=1e-5 * np.max(np.abs(zd)))
    # beyond the fade (5 m = 0.25 s at 20 m/s) the road is the raw profile driven at V
    late = t > 0.25
    np.testing.assert_allclose(z[late], road.height(20.0 * t[late]), rtol=0, atol=1e-15)


def test_iso_fast_grid_matches_direct_sum_far_down_the_road() -> None:
    """rows() sums the ISO sinusoids by factorised phases; sample() cosine by cosine: same road."""
    p = params(**{"road.type": "iso8608", "road.iso_class": "E", "road.speed": 27.0})
    road = make_road(p)
    dt = 1e-3
    k0 = 1_000_000  # 1000 s, 27 km down the road
    rows = road.rows(500, dt, k0=k0)
    k = np.arange(k0, k0 + 500)
    # both sums carry the rounding of the phases k_i x ~ 5e5 rad: ~1e-10 rad
    np.testing.assert_allclose(rows[:, 2:6], road.sample(k * dt).T, rtol=0, atol=1e-9)
    assert road.delay / dt % 1.0 > 1e-6  # this speed puts the rear delay between grid points
