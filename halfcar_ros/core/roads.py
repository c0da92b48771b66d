"""Road profiles under the front and rear tyre (MODEL.md section 8), as functions of time.

``make_road(params)`` builds a :class:`RoadProfile` from ``params.road`` (and the wheelbase
``a + b`` of ``params.vehicle``): ``sine`` (the seed road), ``bump``, ``iso8608`` (classes A..H,
a seeded sum of sinusoids on geometric bands, faded in over ``iso_fade_length``), ``csv`` (a
measured profile, C1 cubic Hermite between its points, held after its last) and ``flat``.  With
``road.rear_delay`` the rear wheel meets the front wheel's road ``(a + b)/V`` later.  Heights in
m, rates in m/s, time in s, distance in m; the road is 0 before it starts.

:meth:`RoadProfile.sample` gives the right limit where the rate jumps; :meth:`RoadProfile.row`
gives, for step k, the right limit at t_k and the left limit at t_(k+1), so that the plant's
Hermite interpolation over [t_k, t_(k+1)] sees the road of that step only.  The formulas and the
choices behind them are in MODEL.md sections 8 and 12; bad CSV files raise :class:`ParamError`
naming the file and the line.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import numpy.typing as npt

from halfcar_ros.core.params import ParamError, Params, RoadParams
from halfcar_ros.topics import ROAD

FloatArray = npt.NDArray[np.float64]

#: ISO 8608 class means G_d(n_0) [m^3] at n_0 = 0.1 cycles/m, classes A..H.
ISO_GD_N0: dict[str, float] = {
    "A": 16e-6,
    "B": 64e-6,
    "C": 256e-6,
    "D": 1024e-6,
    "E": 4096e-6,
    "F": 16384e-6,
    "G": 65536e-6,
    "H": 262144e-6,
}
ISO_N0 = 0.1  #: reference spatial frequency [cycles/m]

_CHUNK = 2048  # rows cached per evaluation by RoadProfile.row

#: Times within this many seconds of a start or a jump count as that instant [s] (so the rear
#: wheel's start at tau = (a+b)/V lands on the grid point despite rounding of k h - tau).
TIME_EPS = 1e-12


class RoadProfile:
    """A road under both tyres.  Subclasses define the front road ``_front(t, left)`` for t >= 0.

    ``delay`` is the rear wheel's delay ``tau`` [s].
    """

    kind = "road"

    def __init__(self, delay: float) -> None:
        if not delay >= 0.0:
            raise ValueError(f"rear delay must be >= 0, got {delay}")
        self.delay = float(delay)
        self._cache_dt = -1.0
        self._cache_k0 = -1
        self._cache: FloatArray = np.empty((0, ROAD.size))

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        """Front road height [m] and rate [m/s] at times ``t`` (only t >= 0 is used)."""
        raise NotImplementedError

    def front(self, t: FloatArray | float, left: bool = False) -> tuple[FloatArray, FloatArray]:
        """Front road (height, rate) at ``t``; 0 before the road starts (t < 0).

        ``left=True`` gives the left limits (where the rate jumps), else the right limits.
        """
        tt = np.asarray(t, dtype=np.float64)
        z, zd = self._front(np.maximum(tt, 0.0), left)
        started = self._started(tt, left)
        return np.where(started, z, 0.0), np.where(started, zd, 0.0)

    @staticmethod
    def _started(t: FloatArray, left: bool) -> npt.NDArray[np.bool_]:
        """Whether the road has started at ``t`` (times within :data:`TIME_EPS` of 0 count as 0)."""
        return t > TIME_EPS if left else t >= -TIME_EPS

    def jump_times(self) -> tuple[float, ...]:
        """Front-road times [s] where the left and right limits of height or rate may differ."""
        return (0.0,)

    def _grid(self, k: FloatArray, dt: float) -> FloatArray:
        """road4 (right limits) at the grid times ``k dt``; (4, len(k)).  Subclasses may do it faster."""
        return self.sample(k * dt)

    def sample(self, t: FloatArray | float, left: bool = False) -> FloatArray:
        """``road4 = (z_rf, z_rr, z_rf_dot, z_rr_dot)`` at ``t`` [m, m, m/s, m/s]: shape ``(4,) + shape(t)``.

        Exact (no interpolation); the right limit at a jump of the rate unless ``left``.
        """
        tt = np.asarray(t, dtype=np.float64)
        zf, vf = self.front(tt, left)
        if self.delay == 0.0:
            zr, vr = zf, vf
        else:
            zr, vr = self.front(tt - self.delay, left)
        out: FloatArray = np.stack([zf, zr, vf, vr]).astype(np.float64)
        return out

    def rows(self, n: int, dt: float, k0: int = 0) -> FloatArray:
        """ROAD rows of steps ``k0 .. k0+n-1`` at step ``dt`` [s]: (n, ROAD.size), field order of ROAD.

        Row k: ``t_k = k dt``, ``k``, the road at t_k (right limit) and at t_(k+1) (left limit).
        """
        k = np.arange(k0, k0 + n + 1, dtype=np.float64)
        grid = self._grid(k, dt)
        t1 = k[1:] * dt
        end = grid[:, 1:].copy()
        for jump in self.jump_times():
            for shift in {0.0, self.delay}:
                at = np.flatnonzero(np.abs(t1 - (jump + shift)) <= TIME_EPS)
                if at.size:
                    end[:, at] = self.sample(t1[at], left=True)
        out = np.empty((n, ROAD.size), dtype=np.float64)
        out[:, 0] = k[:-1] * dt
        out[:, 1] = k[:-1]
        out[:, 2:6] = grid[:, :-1].T
        out[:, 6:10] = end.T
        return out

    def row(self, k: int, dt: float) -> FloatArray:
        """The ROAD row of step ``k`` (see :meth:`rows`); computed in cached, aligned chunks, so cheap per call.

        Equal to ``rows(n, dt)[k]`` to round-off (exactly for every road but ISO 8608, whose fast
        grid sum groups the terms per chunk).  The row is a read-only view into the cache (copy it
        to modify it).
        """
        i = k - self._cache_k0
        if dt != self._cache_dt or i < 0 or i >= self._cache.shape[0]:
            k0 = (k // _CHUNK) * _CHUNK  # aligned chunks: row(k) does not depend on the order of calls
            self._cache = self.rows(_CHUNK, dt, k0)
            self._cache.flags.writeable = False
            self._cache_k0 = k0
            self._cache_dt = dt
            i = k - k0
        out: FloatArray = self._cache[i]
        return out


class FlatRoad(RoadProfile):
    """Level road, z = 0."""

    kind = "flat"

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        return np.zeros_like(t), np.zeros_like(t)


class SineRoad(RoadProfile):
    """The seed road ``z(t) = A sin(2 pi f t)`` for t >= 0 (0 before)."""

    kind = "sine"

    def __init__(self, amplitude: float, frequency: float, delay: float) -> None:
        super().__init__(delay)
        self.amplitude = float(amplitude)
        self.frequency = float(frequency)

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        w = 2.0 * math.pi * self.frequency
        return self.amplitude * np.sin(w * t), self.amplitude * w * np.cos(w * t)


class BumpRoad(RoadProfile):
    """One-cosine bump of height A, length L [m] at speed V [m/s], met by the front wheel at t_0 [s]."""

    kind = "bump"

    def __init__(self, height: float, length: float, speed: float, start: float, delay: float) -> None:
        super().__init__(delay)
        self.height = float(height)
        self.length = float(length)
        self.speed = float(speed)
        self.start = float(start)

    @property
    def duration(self) -> float:
        """Time the wheel spends on the bump, L/V [s]."""
        return self.length / self.speed

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        w = 2.0 * math.pi * self.speed / self.length
        s = t - self.start
        on = (s >= 0.0) & (s <= self.duration)
        z = 0.5 * self.height * (1.0 - np.cos(w * s))
        zd = 0.5 * self.height * w * np.sin(w * s)
        return np.where(on, z, 0.0), np.where(on, zd, 0.0)


class IsoRoad(RoadProfile):
    """ISO 8608 random road (sum of sinusoids, seeded phases), see the module docstring."""

    kind = "iso8608"

    def __init__(
        self,
        road_class: str,
        seed: int,
        n_min: float,
        n_max: float,
        count: int,
        speed: float,
        delay: float,
        fade_length: float = 0.0,
    ) -> None:
        super().__init__(delay)
        if road_class not in ISO_GD_N0:
            raise ValueError(f"ISO 8608 class must be one of A..H, got {road_class!r}")
        if not 0.0 < n_min < n_max or count < 1:
            raise ValueError(f"need 0 < n_min < n_max and count >= 1, got {n_min}, {n_max}, {count}")
        self.road_class = road_class
        self.seed = int(seed)
        self.speed = float(speed)
        self.fade_length = float(fade_length)
        edges = np.geomspace(n_min, n_max, count + 1)
        #: spatial frequencies n_i [cycles/m] (geometric band centres) and band widths dn_i
        self.n = np.sqrt(edges[:-1] * edges[1:])
        self.dn = np.diff(edges)
        #: G_d(n_i) [m^3]
        self.gd = ISO_GD_N0[road_class] * (self.n / ISO_N0) ** -2.0
        self.amplitude = np.sqrt(2.0 * self.gd * self.dn)
        self.phase = np.random.default_rng(self.seed).uniform(0.0, 2.0 * math.pi, count)

    def height(self, x: FloatArray | float, block: int = 4096) -> FloatArray:
        """Raw (untapered) profile ``h(x)`` [m] at distances ``x`` [m]."""
        return self._profile(np.asarray(x, dtype=np.float64), block, slope=False)[0]

    def _profile(self, x: FloatArray, block: int = 4096, slope: bool = True) -> tuple[FloatArray, FloatArray]:
        """h(x) [m] and (if ``slope``) dh/dx [-], summed in blocks of points to bound memory."""
        flat = x.reshape(-1)
        h = np.empty_like(flat)
        dh = np.zeros_like(flat)
        k = 2.0 * math.pi * self.n
        ak = self.amplitude * k
        for i in range(0, flat.size, block):
            arg = np.multiply.outer(flat[i : i + block], k) + self.phase
            h[i : i + block] = np.cos(arg) @ self.amplitude
            if slope:
                dh[i : i + block] = -(np.sin(arg) @ ak)
        return h.reshape(x.shape), dh.reshape(x.shape)

    def _profile_uniform(self, x0: float, dx: float, count: int) -> tuple[FloatArray, FloatArray]:
        """h and dh/dx at ``x0 + j dx``, j = 0..count-1, by factorising the phases (fast, same sum).

        With ``j = J B + m``: ``h_j = Re sum_i (c_i e^{i k_i (x0 + J B dx)}) e^{i k_i m dx}``, i.e. real
        matrix products (Re Re - Im Im) instead of a cosine per point and component.
        """
        block = max(1, math.isqrt(count))
        n_outer = -(-count // block)
        k = 2.0 * math.pi * self.n
        c = self.amplitude * np.exp(1j * (k * x0 + self.phase))
        outer = np.exp(1j * np.multiply.outer(np.arange(n_outer) * (block * dx), k)) * c
        inner = np.exp(1j * np.multiply.outer(np.arange(block) * dx, k))
        both = np.concatenate([outer, outer * (1j * k)])
        prod = both.real @ inner.real.T - both.imag @ inner.imag.T
        h = prod[:n_outer].reshape(-1)[:count]
        dh = prod[n_outer:].reshape(-1)[:count]
        return h, dh

    def _taper(self, x: FloatArray, h: FloatArray, dh: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Faded-in height [m] and rate [m/s] from the raw profile and its slope at distances ``x``."""
        if self.fade_length <= 0.0:
            return h, self.speed * dh
        xf = self.fade_length
        inside = x < xf
        w = np.where(inside, 0.5 * (1.0 - np.cos(math.pi * x / xf)), 1.0)
        dw = np.where(inside, 0.5 * math.pi / xf * np.sin(math.pi * x / xf), 0.0)
        return w * h, self.speed * (dw * h + w * dh)

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        x = self.speed * t
        h, dh = self._profile(x)
        return self._taper(x, h, dh)

    def _grid(self, k: FloatArray, dt: float) -> FloatArray:
        """road4 at the grid times ``k dt`` (uniform k), via :meth:`_profile_uniform`.

        When the rear delay is a whole number ``m`` of steps, the rear samples are the front samples
        ``m`` steps earlier, computed in the same pass.
        """
        out = np.empty((4, k.size), dtype=np.float64)
        t = k * dt
        lag = self.delay / dt
        m = round(lag)
        if self.delay > 0.0 and abs(lag - m) < 1e-9:
            t_all = np.concatenate([(k[0] - m + np.arange(m)) * dt, t])
            front_all = self._front_uniform(t_all, dt)
            out[0], out[2] = front_all[0][m:], front_all[1][m:]
            out[1], out[3] = front_all[0][: k.size], front_all[1][: k.size]
            return out
        out[0], out[2] = self._front_uniform(t, dt)
        if self.delay == 0.0:
            out[1], out[3] = out[0], out[2]
        else:
            out[1], out[3] = self._front_uniform(t - self.delay, dt)
        return out

    def _front_uniform(self, t: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
        """Front road at uniformly spaced times ``t`` (step ``dt``), 0 before the start."""
        h, dh = self._profile_uniform(self.speed * float(t[0]), self.speed * dt, t.size)
        z, zd = self._taper(self.speed * np.maximum(t, 0.0), h, dh)
        started = self._started(t, left=False)
        return np.where(started, z, 0.0), np.where(started, zd, 0.0)

    def jump_times(self) -> tuple[float, ...]:
        return () if self.fade_length > 0.0 else (0.0,)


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
    file = Path(path)
    if not file.is_file():
        raise ParamError(source, "", "CSV road file not found" if not file.exists() else "CSV road path is not a file")
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ParamError(source, "", "CSV road file is not a text (UTF-8) file") from None
    except OSError as exc:
        raise ParamError(source, "", f"cannot read CSV road file: {exc.strerror}") from None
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


def rear_delay(params: Params) -> float:
    """The rear wheel's delay tau [s]: (a + b)/V with ``road.rear_delay``, else 0."""
    return (params.vehicle.a + params.vehicle.b) / params.road.speed if params.road.rear_delay else 0.0


def road_coverage_warning(road: RoadProfile, params: Params) -> str | None:
    """One line if a CSV road's data ends before the run does (its height is then held), else None.

    The front wheel reads the road at ``t`` up to ``sim.duration``; the rear wheel ``tau`` later
    on the same data, so the front wheel decides.
    """
    if not isinstance(road, CsvRoad):
        return None
    end = float(road.t_knots[-1])
    duration = params.sim.duration
    if end >= duration - 1e-9:
        return None
    where = f"x = {end * road.speed:g} m at V = {road.speed:g} m/s, " if road.abscissa == "distance" else ""
    return (
        f"road.csv_path {road.path}: the profile ends at t = {end:g} s ({where}front wheel) and the run lasts "
        f"{duration:g} s: the height is held at {float(road.z_knots[-1]):g} m over the last {duration - end:g} s"
    )


def make_road(params: Params) -> RoadProfile:
    """The :class:`RoadProfile` described by ``params.road`` (type sine, bump, iso8608, csv or flat)."""
    r: RoadParams = params.road
    tau = rear_delay(params)
    if r.type == "sine":
        return SineRoad(r.sine_amplitude, r.sine_frequency, tau)
    if r.type == "bump":
        return BumpRoad(r.bump_height, r.bump_length, r.speed, r.bump_start, tau)
    if r.type == "iso8608":
        return IsoRoad(
            r.iso_class, r.iso_seed, r.iso_n_min, r.iso_n_max, r.iso_n_count, r.speed, tau, r.iso_fade_length
        )
    if r.type == "csv":
        try:
            return CsvRoad(r.csv_path, r.csv_abscissa, r.speed, tau)
        except ParamError as exc:  # the file's own error, and which parameter named the file
            raise ParamError(exc.source, exc.param, f"{exc.message} (the road.csv_path of {params.source})") from None
    if r.type == "flat":
        return FlatRoad(tau)
    raise ParamError(params.source, "road.type", f"got '{r.type}'; allowed: sine, bump, iso8608, csv, flat")
