"""Elementary statistics of a sampled signal: RMS, peak, jerk, settling time (``nan`` where undefined)."""

from __future__ import annotations

import math

import numpy as np

from halfcar_ros.topics import FloatArray


def rms(x: FloatArray) -> float:
    """Root mean square of the samples (``nan`` for an empty array)."""
    x = np.asarray(x, dtype=np.float64)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def peak(x: FloatArray) -> float:
    """Largest absolute sample (``nan`` for an empty array)."""
    x = np.asarray(x, dtype=np.float64)
    return float(np.max(np.abs(x))) if x.size else math.nan


def jerk_rms(t: FloatArray, acc: FloatArray) -> float:
    """RMS of the difference quotient ``diff(acc)/diff(t)`` (units of acc per second)."""
    t = np.asarray(t, dtype=np.float64)
    acc = np.asarray(acc, dtype=np.float64)
    if t.size < 2:
        return math.nan
    return rms(np.diff(acc) / np.diff(t))


def settling_time(t: FloatArray, q: FloatArray, rel: float = 0.02, abs_band: float = 0.0) -> float:
    """First sample time after which ``|q| <= max(rel |q[0]|, abs_band)`` for the rest of the run.

    ``t[0]`` if ``q`` never leaves the band; ``nan`` if the last sample is outside it (not settled).
    """
    t = np.asarray(t, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if q.size == 0:
        return math.nan
    band = max(rel * abs(float(q[0])), abs_band)
    outside = np.nonzero(np.abs(q) > band)[0]
    if outside.size == 0:
        return float(t[0])
    last = int(outside[-1])
    if last == q.size - 1:
        return math.nan
    return float(t[last + 1])
