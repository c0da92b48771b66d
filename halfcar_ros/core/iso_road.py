"""The ISO 8608 random road: a seeded sum of sinusoids on geometric bands, faded in (MODEL.md section 8).

Classes A..H by their mean ``G_d(n_0)``; spatial frequencies ``n_min..n_max`` in ``count``
geometric bands, each a cosine of amplitude ``sqrt(2 G_d(n_i) dn_i)`` and a seeded random phase;
faded in over ``fade_length`` metres with a raised cosine so the road starts level.  The step rows
sum the sinusoids by factorised phases (matrix products), far faster than a cosine per point.
"""

from __future__ import annotations

import math

import numpy as np

from halfcar_ros.core.road_profile import FloatArray, RoadProfile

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
