"""The ISO 2631-1 W_k frequency weighting of vertical acceleration (MODEL.md sections 9 and 12).

:func:`wk_response` is the analytic W_k; :func:`weighted_rms` defaults to the causal IIR form
(``method="iir"``: bilinear sections, each pre-warped), with the FFT of the analog response
(``"fft"``) as its check.  At a sampling rate too low to represent the band limits (f1, f2 at or
above 0.45 fs) those sections are dropped; a rate too low for the other sections is an error.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping

import numpy as np
from scipy import signal

from halfcar_ros.core.signal_stats import rms
from halfcar_ros.topics import FloatArray


class _WkParams:
    f1 = 0.4
    f2 = 100.0
    q1 = 1.0 / math.sqrt(2.0)
    q2 = 1.0 / math.sqrt(2.0)
    f3 = 12.5
    f4 = 12.5
    q4 = 0.63
    f5 = 2.37
    q5 = 0.91
    f6 = 3.35
    q6 = 0.91


#: The W_k frequencies [Hz] and quality factors of ISO 2631-1 (MODEL.md section 9).
WK = _WkParams()


def _wk_sections(w: Mapping[str, float]) -> list[tuple[list[float], list[float]]]:
    """Analog sections (numerator, denominator in descending powers of s) of W_k for angular frequencies ``w``."""
    q = WK
    sections: list[tuple[list[float], list[float]]] = []
    if "w1" in w:
        sections.append(([1.0, 0.0, 0.0], [1.0, w["w1"] / q.q1, w["w1"] ** 2]))  # high pass
    if "w2" in w:
        sections.append(([w["w2"] ** 2], [1.0, w["w2"] / q.q2, w["w2"] ** 2]))  # low pass
    w3, w4, w5, w6 = w["w3"], w["w4"], w["w5"], w["w6"]
    sections.append(([1.0 / w3, 1.0], [1.0 / w4**2, 1.0 / (q.q4 * w4), 1.0]))  # a-v transition
    g = (w5 / w6) ** 2
    sections.append(([g / w5**2, g / (q.q5 * w5), g], [1.0 / w6**2, 1.0 / (q.q6 * w6), 1.0]))  # upward step
    return sections


def _angular(prewarp_fs: float | None) -> dict[str, float]:
    q = WK
    out: dict[str, float] = {}
    for name, f in (("w1", q.f1), ("w2", q.f2), ("w3", q.f3), ("w4", q.f4), ("w5", q.f5), ("w6", q.f6)):
        if prewarp_fs is None:
            out[name] = 2.0 * math.pi * f
        elif f < 0.45 * prewarp_fs:
            out[name] = 2.0 * prewarp_fs * math.tan(math.pi * f / prewarp_fs)
        elif name in ("w1", "w2"):
            continue  # band limit not representable at this rate: dropped (see module docstring)
        else:
            raise ValueError(f"sampling rate {prewarp_fs} Hz too low for the W_k weighting (needs > {f / 0.45:.1f} Hz)")
    return out


def wk_response(f: FloatArray | float) -> FloatArray:
    """Complex analog response ``W_k(j 2 pi f)`` of ISO 2631-1 at frequencies ``f`` [Hz]."""
    s = 2j * np.pi * np.asarray(f, dtype=np.float64)
    h = np.ones_like(s)
    for num, den in _wk_sections(_angular(None)):
        h = h * np.polyval(num, s) / np.polyval(den, s)
    return h


def wk_magnitude(f: FloatArray | float) -> FloatArray:
    """``|W_k(f)|`` (dimensionless) at frequencies ``f`` [Hz]."""
    return np.abs(wk_response(f))


@functools.lru_cache(maxsize=64)
def _wk_sos(fs: float) -> FloatArray:
    """Second-order sections of the digital W_k at sampling rate ``fs`` (bilinear, pre-warped per section).

    Cached per rate (a sweep computes it for every run); the array is read-only."""
    sos_rows: list[FloatArray] = []
    for num, den in _wk_sections(_angular(fs)):
        b, a = signal.bilinear(num, den, fs=fs)
        b = np.concatenate((np.zeros(3 - len(b)), b)) if len(b) < 3 else b
        a = np.concatenate((np.zeros(3 - len(a)), a)) if len(a) < 3 else a
        b = np.asarray(b, dtype=np.float64) / a[0]
        a = np.asarray(a, dtype=np.float64) / a[0]
        sos_rows.append(np.concatenate((b, a)))
    sos = np.vstack(sos_rows)
    sos.flags.writeable = False
    return sos


def weighted_signal(x: FloatArray, fs: float, method: str = "iir") -> FloatArray:
    """The W_k-weighted history of acceleration ``x`` [m/s^2] sampled at ``fs`` [Hz] (see module docstring)."""
    x = np.asarray(x, dtype=np.float64)
    if method == "iir":
        return np.asarray(signal.sosfilt(_wk_sos(fs).copy(), x), dtype=np.float64)
    if method == "fft":
        spectrum = np.fft.rfft(x)
        freqs = np.asarray(np.fft.rfftfreq(x.size, d=1.0 / fs), dtype=np.float64)
        return np.asarray(np.fft.irfft(spectrum * wk_response(freqs), n=x.size), dtype=np.float64)
    raise ValueError(f"unknown weighting method '{method}' (allowed: iir, fft)")


def weighted_rms(x: FloatArray, fs: float, method: str = "iir") -> float:
    """ISO 2631-1 frequency-weighted RMS ``a_w`` [m/s^2] of a vertical acceleration history."""
    return rms(weighted_signal(x, fs, method))
