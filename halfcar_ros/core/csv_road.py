"""A measured road from a CSV file: the file read and checked, and C1 cubic Hermite between its points.

The file has two columns, the abscissa (time [s] or distance [m], strictly increasing) and the
height [m], separated by commas, semicolons or whitespace, with ``#`` comments and one optional
header line.  Between the points the road is the cubic Hermite polynomial with three-point knot
slopes; outside its points the height is held (rate 0).  A bad file is a :class:`ParamError`
naming the file and the line (MODEL.md sections 8 and 12).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from halfcar_ros.core.params import ParamError
from halfcar_ros.core.road_profile import FloatArray, RoadProfile


class CsvRoad(RoadProfile):
    """Measured profile from a CSV file (see the module docstring for the format and the interpolation)."""

    kind = "csv"

    def __init__(self, path: str | Path, abscissa: str, speed: float, delay: float) -> None:
        super().__init__(delay)
        if abscissa not in ("time", "distance"):
            raise ValueError(f"abscissa must be 'time' or 'distance', got {abscissa!r}")
        self.path = str(path)
        self.abscissa = abscissa
        self.speed = float(speed)
        x, y = read_profile_csv(path, abscissa)
        #: knot times [s] and heights [m]
        self.t_knots = x / self.speed if abscissa == "distance" else x
        self.z_knots = y
        self.slopes = _three_point_slopes(self.t_knots, y)

    def jump_times(self) -> tuple[float, ...]:
        return (0.0, float(self.t_knots[0]), float(self.t_knots[-1]))

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        tk, zk, mk = self.t_knots, self.z_knots, self.slopes
        tc = np.clip(t, tk[0], tk[-1])
        i = np.clip(np.searchsorted(tk, tc, side="right") - 1, 0, tk.size - 2)
        hseg = tk[i + 1] - tk[i]
        s = (tc - tk[i]) / hseg
        s2 = s * s
        s3 = s2 * s
        z = (
            (2 * s3 - 3 * s2 + 1) * zk[i]
            + (-2 * s3 + 3 * s2) * zk[i + 1]
            + hseg * ((s3 - 2 * s2 + s) * mk[i] + (s3 - s2) * mk[i + 1])
        )
        zd = (6 * s2 - 6 * s) * (zk[i] - zk[i + 1]) / hseg + (3 * s2 - 4 * s + 1) * mk[i] + (3 * s2 - 2 * s) * mk[i + 1]
        inside = (t > tk[0]) & (t < tk[-1]) if left else (t >= tk[0]) & (t < tk[-1])
        if left:
            inside |= t == tk[-1]
        return z, np.where(inside, zd, 0.0)


def _three_point_slopes(x: FloatArray, y: FloatArray) -> FloatArray:
    """Knot slopes: interior (h0 s1 + h1 s0)/(h0 + h1), ends the one-sided secant."""
    hh = np.diff(x)
    sec = np.diff(y) / hh
    m = np.empty_like(y)
    m[0] = sec[0]
    m[-1] = sec[-1]
    if y.size > 2:
        h0, h1 = hh[:-1], hh[1:]
        m[1:-1] = (h0 * sec[1:] + h1 * sec[:-1]) / (h0 + h1)
    return m


_SPLIT = re.compile(r"[,;\s]+")


def read_profile_csv(path: str | Path, abscissa: str = "time") -> tuple[FloatArray, FloatArray]:
    """Read a two-column road CSV: (abscissa [s or m], height [m]) as float arrays.

    Raises :class:`ParamError` with ``source = path`` and a message that starts with the line
    number: a missing or unreadable file, no data, a non-numeric or non-finite value, a wrong
    number of columns, fewer than two points, or an abscissa that does not increase strictly.
    """
    source = str(path)
    return _parse_profile(_read_text(Path(path), source), source, abscissa)


def _read_text(file: Path, source: str) -> str:
    if not file.is_file():
        raise ParamError(source, "", "CSV road file not found" if not file.exists() else "CSV road path is not a file")
    try:
        return file.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ParamError(source, "", "CSV road file is not a text (UTF-8) file") from None
    except OSError as exc:
        raise ParamError(source, "", f"cannot read CSV road file: {exc.strerror}") from None


def _parse_profile(text: str, source: str, abscissa: str) -> tuple[FloatArray, FloatArray]:
    """The data rows of a road CSV's text (comments, blank lines and one header line skipped)."""
    unit = "s" if abscissa == "time" else "m"
    xs: list[float] = []
    ys: list[float] = []
    lines: list[int] = []
    first_content = True
    header = 0
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c for c in _SPLIT.split(line) if c]
        is_first = first_content
        first_content = False
        try:
            values = [float(c) for c in cells]
        except ValueError:
            if is_first:
                header = number
                continue  # header line
            bad = next(c for c in cells if not _is_float(c))
            raise ParamError(
                source, "", f"line {number}: '{bad}' is not a number; expected two numeric columns '{abscissa},height'"
            ) from None
        if len(values) != 2:
            raise ParamError(
                source, "", f"line {number}: expected 2 columns '{abscissa},height', got {len(values)}: '{line}'"
            )
        if not all(math.isfinite(v) for v in values):
            raise ParamError(source, "", f"line {number}: non-finite value in '{line}'; allowed: finite numbers")
        if xs and not values[0] > xs[-1]:
            raise ParamError(
                source,
                "",
                f"line {number}: {abscissa} {values[0]:g} {unit} is not greater than {xs[-1]:g} {unit} on line "
                f"{lines[-1]}; the first column must increase strictly",
            )
        xs.append(values[0])
        ys.append(values[1])
        lines.append(number)
    if not xs:
        where = f"line {header}: a header but" if header else "line 1:"
        raise ParamError(source, "", f"{where} no data rows; expected lines of two numbers '{abscissa},height'")
    if len(xs) < 2:
        raise ParamError(source, "", f"line {lines[0]}: only one data row; at least 2 are needed")
    return np.array(xs, dtype=np.float64), np.array(ys, dtype=np.float64)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
