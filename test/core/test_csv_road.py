"""CSV roads: the C1 Hermite spline through the points, held outside them; bad files name the file and the line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from halfcar_ros.core.csv_road import CsvRoad, read_profile_csv
from halfcar_ros.core.params import ParamError, Params, defaults
from halfcar_ros.core.roads import make_road


def params(**values: object) -> Params:
    return defaults().with_values(**values)  # type: ignore[arg-type]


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
