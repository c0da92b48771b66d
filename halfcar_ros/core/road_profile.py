"""A road under the front and rear tyre as functions of time, sampled exactly and as ROAD rows.

:class:`RoadProfile` is the base of every road kind (:mod:`~halfcar_ros.core.roads`): a subclass
defines the front road; the rear wheel meets it ``delay`` later; the road is 0 before it starts.
Heights in m, rates in m/s, time in s.  :meth:`RoadProfile.sample` gives the right limit where the
rate jumps; :meth:`RoadProfile.row` gives, for step k, the right limit at t_k and the left limit
at t_(k+1), so that the plant's Hermite interpolation over [t_k, t_(k+1)] sees the road of that
step only (MODEL.md sections 8 and 12).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from halfcar_ros.topics import ROAD

FloatArray = npt.NDArray[np.float64]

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
