"""Road profiles (MODEL.md section 8) against their closed forms, ISO 8608's PSD, and bad CSV files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch

from halfcar_ros.core.params import ParamError, Params, defaults
from halfcar_ros.core.plant import hermite_road
from halfcar_ros.core.roads import (
    ISO_GD_N0,
    BumpRoad,
    CsvRoad,
    IsoRoad,
    make_road,
    read_profile_csv,
    road_coverage_warning,
)
from halfcar_ros.topics import ROAD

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


def test_rows_layout_and_continuity() -> None:
    dt = 1e-3
    for p in (params(), params(**{"road.type": "bump"}), params(**{"road.type": "iso8608"})):
        road = make_road(p)
        rows = road.rows(3000, dt)
        assert rows.shape == (3000, ROAD.size)
        k = np.arange(3000)
        np.testing.assert_array_equal(rows[:, 0], k * dt)
        np.testing.assert_array_equal(rows[:, 1], k)
        np.testing.assert_allclose(rows[:, 2:6], road.sample(k * dt).T, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rows[:-1, 6:8], rows[1:, 2:4], rtol=0, atol=1e-16)  # heights continuous
        np.testing.assert_allclose(rows[:, 6:10], road.sample((k + 1) * dt, left=True).T, rtol=0, atol=1e-12)
        seq = [road.row(kk, dt) for kk in (0, 1, 2047, 2048, 2999, 123)]  # row() (cached chunks) == rows()
        np.testing.assert_allclose(seq, rows[[0, 1, 2047, 2048, 2999, 123]], rtol=0, atol=1e-12)
        fresh = make_road(p)
        np.testing.assert_array_equal(
            [fresh.row(kk, dt) for kk in (2999, 2048, 0, 123, 2047, 1)], np.array(seq)[[4, 3, 0, 5, 2, 1]]
        )
    # the sine's rear kink at tau = 165 steps: row 164 ends with the left limit (rate 0), row 165 starts with 2 pi f A
    rows = make_road(params()).rows(200, dt)
    assert rows[164, ROAD.index("z_rr_dot_end")] == 0.0
    assert rows[165, ROAD.index("z_rr_dot")] == pytest.approx(0.03 * 10 * math.pi)


def test_hermite_midstep_error_sine() -> None:
    """Cubic Hermite mid-step value from a ROAD row vs the exact seed sine: <= h^4 max|z''''|/384."""
    road = make_road(params(**{"road.rear_delay": False}))
    w = 10 * math.pi
    for dt in (1e-3, 2e-3):
        worst = max(abs(hermite_road(road.row(k, dt), 0.5, dt)[0] - road.sample((k + 0.5) * dt)[0]) for k in range(300))
        bound = 0.03 * w**4 * dt**4 / 384
        assert 0.5 * bound < worst <= bound * 1.0001


# ----------------------------------------------------------------------------------------------
# ISO 8608
# ----------------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------------
# CSV profiles
# ----------------------------------------------------------------------------------------------
def test_csv_time_and_distance_profiles(tmp_path: Path) -> None:
    xs = np.linspace(0.0, 2.0, 21)
    ys = 0.01 * xs**2 - 0.003 * xs  # a quadratic: the three-point slopes are exact in the interior
    f = tmp_path / "quad.csv"
    f.write_text(
        "# measured\ntime,height\n" + "".join(f"{a!r}, {b!r}\n" for a, b in zip(xs.tolist(), ys.tolist(), strict=True))
    )
    p = params(**{"road.type": "csv", "road.csv_path": str(f), "road.rear_delay": False})
    road = make_road(p)
    assert isinstance(road, CsvRoad)
    t = np.linspace(0.1, 1.9, 999)  # interior segments: the Hermite cubic reproduces the quadratic exactly
    z, _, zd, _ = road.sample(t)
    np.testing.assert_allclose(z, 0.01 * t**2 - 0.003 * t, atol=1e-15)
    np.testing.assert_allclose(zd, 0.02 * t - 0.003, atol=1e-13)
    np.testing.assert_allclose(road.sample(xs)[0], ys, atol=1e-16)  # passes through the points
    # outside the data: held, rate 0; before t = 0: 0
    assert road.sample(2.5)[0] == pytest.approx(ys[-1]) and road.sample(2.5)[2] == 0.0
    assert road.sample(-0.1)[0] == 0.0
    # distance abscissa: x / V
    g = tmp_path / "dist.csv"
    g.write_text("".join(f"{a * 20.0!r};{b!r}\n" for a, b in zip(xs.tolist(), ys.tolist(), strict=True)))
    by_distance = make_road(p.with_values(**{"road.csv_path": str(g), "road.csv_abscissa": "distance"}))
    np.testing.assert_allclose(by_distance.sample(t), road.sample(t), atol=1e-14)


def test_csv_rate_is_the_derivative_of_the_spline(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    xs = np.cumsum(rng.uniform(0.01, 0.1, 40))
    ys = rng.normal(0.0, 0.01, 40)
    f = tmp_path / "rough.csv"
    f.write_text("".join(f"{a!r},{b!r}\n" for a, b in zip(xs.tolist(), ys.tolist(), strict=True)))
    road = CsvRoad(f, "time", 20.0, 0.0)
    t = np.linspace(xs[0] + 1e-3, xs[-1] - 1e-3, 50001)
    z, _, zd, _ = road.sample(t)
    dt = t[1] - t[0]
    fd = (z[2:] - z[:-2]) / (2 * dt)
    away = np.min(np.abs(t[1:-1, None] - xs[None, :]), axis=1) > 2 * dt  # the curvature jumps at the knots
    np.testing.assert_allclose(zd[1:-1][away], fd[away], atol=1e-5 * np.max(np.abs(zd)))
    # C1: the rate is continuous across the knots
    for knot in xs[1:-1]:
        assert road.sample(knot - 1e-9)[2] == pytest.approx(road.sample(knot + 1e-9)[2], abs=1e-5)


BAD_CSV = {
    "empty": ("", "line 1: no data rows"),
    "header_only": ("# comment\ntime,height\n", "line 2: a header but no data rows"),
    "non_numeric": ("time,height\n0,0\n0.1,abc\n", "line 3: 'abc' is not a number"),
    "non_numeric_first_col": ("0,0\n0.1,0.0\nx1,0.2\n", "line 3: 'x1' is not a number"),
    "three_columns": ("0,0\n0.1,0.0,5\n", "line 2: expected 2 columns"),
    "one_column": ("0,0\n0.1\n", "line 2: expected 2 columns"),
    "not_increasing": (
        "time,height\n0,0\n0.2,0.01\n0.2,0.02\n",
        "line 4: time 0.2 s is not greater than 0.2 s on line 3",
    ),
    "decreasing": ("0,0\n\n# gap\n0.5,0.01\n0.3,0.02\n", "line 5: time 0.3 s is not greater than 0.5 s on line 4"),
    "nan": ("0,0\n0.1,nan\n", "line 2: non-finite value"),
    "single_row": ("time,height\n0,0\n", "line 2: only one data row"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv_is_a_param_error_naming_file_and_line(tmp_path: Path, case: str) -> None:
    text, message = BAD_CSV[case]
    f = tmp_path / f"{case}.csv"
    f.write_text(text)
    with pytest.raises(ParamError) as err:
        make_road(params(**{"road.type": "csv", "road.csv_path": str(f)}))
    line = str(err.value)
    assert "\n" not in line
    assert line.startswith(str(f) + ":"), line
    assert message in line, line


def test_missing_and_binary_csv(tmp_path: Path) -> None:
    with pytest.raises(ParamError, match="not found"):
        read_profile_csv(tmp_path / "nope.csv")
    with pytest.raises(ParamError, match="does not exist"):  # caught already when the params are loaded
        params(**{"road.type": "csv", "road.csv_path": str(tmp_path / "nope.csv")})
    b = tmp_path / "bin.csv"
    b.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(ParamError, match=r"bin\.csv: CSV road file is not a text"):
        read_profile_csv(b)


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
