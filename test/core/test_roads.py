"""make_road and the closed-form roads (MODEL.md section 8): the seed sine, the bump, flat, the rear delay."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.core.params import Params, defaults
from halfcar_ros.core.roads import BumpRoad, make_road, road_coverage_warning

TAU = (1.6 + 1.7) / 20.0  # seed wheelbase at the seed speed [s]


def params(**values: object) -> Params:
    return defaults().with_values(**values)  # type: ignore[arg-type]


def test_seed_sine_values_and_rear_delay() -> None:
    road = make_road(defaults())
    t = np.linspace(0.0, 2.0, 2001)
    z_rf, z_rr, v_rf, _ = road.sample(t)
    np.testing.assert_allclose(z_rf, 0.03 * np.sin(10 * math.pi * t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(v_rf, 0.03 * 10 * math.pi * np.cos(10 * math.pi * t), rtol=0, atol=1e-13)
    rear = np.where(t >= TAU, 0.03 * np.sin(10 * math.pi * (t - TAU)), 0.0)
    np.testing.assert_allclose(z_rr, rear, rtol=0, atol=1e-15)
    assert road.delay == pytest.approx(TAU, rel=1e-15)
    # before the road starts it is 0 (documented), including the rate
    assert np.all(road.sample(np.array([-1.0, -1e-9]))[:, :] == 0.0)
    # the rate kink at the rear wheel: right limit = 2 pi f A, left limit = 0
    assert road.sample(TAU)[3] == pytest.approx(0.03 * 10 * math.pi)
    assert road.sample(TAU, left=True)[3] == 0.0
    # custom amplitude and frequency
    other = make_road(params(**{"road.sine_amplitude": 0.01, "road.sine_frequency": 2.0, "road.rear_delay": False}))
    zf, zr, _, _ = other.sample(0.125)
    assert zf == pytest.approx(0.01) and zr == zf


def test_rear_delay_is_exact_for_every_road(tmp_path: Path) -> None:
    csv = tmp_path / "p.csv"
    csv.write_text("time,height\n0,0\n0.4,0.01\n0.9,-0.02\n1.5,0.005\n3,0\n")
    cases = [
        params(),
        params(**{"road.type": "bump"}),
        params(**{"road.type": "iso8608"}),
        params(**{"road.type": "csv", "road.csv_path": str(csv)}),
    ]
    t = np.linspace(0.0, 2.5, 777)
    for p in cases:
        road = make_road(p)
        front = road.sample(t)
        rear = road.sample(t + TAU)
        np.testing.assert_allclose(rear[1], front[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(rear[3], front[2], rtol=0, atol=1e-12)
        same = make_road(p.with_values(**{"road.rear_delay": False})).sample(t)
        np.testing.assert_array_equal(same[1], same[0])
        np.testing.assert_array_equal(same[3], same[2])


def test_bump_shape_duration_and_rate() -> None:
    p = params(**{"road.type": "bump", "road.rear_delay": False})
    road = make_road(p)
    assert isinstance(road, BumpRoad)
    A, L, V, t0 = 0.05, 5.0, 20.0, 0.5
    assert road.duration == pytest.approx(L / V)
    t = np.linspace(0.0, 1.5, 30001)
    z, _, zd, _ = road.sample(t)
    on = (t >= t0) & (t <= t0 + L / V)
    np.testing.assert_allclose(z[on], A / 2 * (1 - np.cos(2 * math.pi * V * (t[on] - t0) / L)), atol=1e-16)
    assert np.all(z[~on] == 0.0) and np.all(zd[~on] == 0.0)
    assert road.sample(t0 + L / (2 * V))[0] == pytest.approx(A, rel=1e-14)  # peak height A mid-bump
    support = t[z > 1e-12]
    assert support[0] == pytest.approx(t0, abs=1e-4) and support[-1] == pytest.approx(t0 + L / V, abs=1e-4)
    # the rate is the derivative of the height (central differences, away from the two curvature jumps)
    dt = t[1] - t[0]
    fd = (z[2:] - z[:-2]) / (2 * dt)
    away = (np.abs(t[1:-1] - t0) > 2 * dt) & (np.abs(t[1:-1] - t0 - L / V) > 2 * dt)
    np.testing.assert_allclose(zd[1:-1][away], fd[away], atol=2e-6)


def test_flat_road_is_zero() -> None:
    road = make_road(params(**{"road.type": "flat"}))
    assert np.all(road.rows(100, 1e-3)[:, 2:] == 0.0)


def test_a_csv_road_that_ends_before_the_run_is_said_to_be_held(tmp_path: Path) -> None:
    f = tmp_path / "short.csv"
    f.write_text("time,height\n0.0,0.0\n1.0,0.02\n3.0,0.015\n")
    p = params(**{"road.type": "csv", "road.csv_path": str(f), "sim.duration": 5.0})
    warning = road_coverage_warning(make_road(p), p)
    assert warning == (
        f"road.csv_path {f}: the profile ends at t = 3 s (front wheel) and the run lasts 5 s: the height is held "
        "at 0.015 m over the last 2 s"
    )
    assert make_road(p).sample(4.0)[0] == pytest.approx(0.015)  # what the warning says
    assert road_coverage_warning(make_road(p), p.with_values(**{"sim.duration": 3.0})) is None
    g = tmp_path / "short_m.csv"
    g.write_text("distance,height\n0.0,0.0\n40.0,0.01\n")  # 40 m at 20 m/s: 2 s
    q = p.with_values(**{"road.csv_path": str(g), "road.csv_abscissa": "distance", "road.speed": 20.0})
    assert "ends at t = 2 s (x = 40 m at V = 20 m/s, front wheel)" in str(road_coverage_warning(make_road(q), q))
    assert road_coverage_warning(make_road(params()), params()) is None  # the seed sine never ends
