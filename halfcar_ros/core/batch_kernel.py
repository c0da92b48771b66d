"""The compiled closed loop of :mod:`halfcar_ros.core.batch`: plant, controller, one scenario after another.

A transcription, operation for operation, of the scalar core's hot paths (the generated code of
:mod:`halfcar_ros.core.plant` and :meth:`halfcar_ros.core.controllers.Controller.step_values`), so
that each scenario reproduces the scalar run to round-off; the test compares every topic of a
random batch with :func:`halfcar_ros.core.simulation.simulate`.  The order of the floating-point
operations is the scalar code's, and numba compiles without ``fastmath`` (no reassociation, no
fused multiply-add), so most runs agree bit for bit.

Compiled with numba (``nopython``, cached on disk): measured on this 2-core machine, a numpy
version vectorised over the scenario axis spends ~80 numpy calls per RK4 stage and is bound by
their overhead (see ``scripts/bench_batch_numpy.py``), while this loop keeps one scenario's state
in registers.  The arrays it reads are packed by :mod:`halfcar_ros.core.batch` (column layouts
there: ``VEH_*``, ``CTL_*``, ``INT_*``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import numba
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

#: status codes of a scenario
OK, DIVERGED, NAN_COMMAND = 0, 1, 2
DIVERGENCE_BOUND = 1.0e6  # the plant's (halfcar_ros.core.plant.DIVERGENCE_BOUND)

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")


def _accelerations(
    zc: float, vz: float, ph: float, vp: float, zf: float, vf: float, zr: float, vr: float,
    uf: float, ur: float, rf: float, rr: float, vrf: float, vrr: float, v: F64, inv_M: float, inv_I: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float]:  # fmt: skip
    """MODEL.md section 3 as the plant's template writes it: (az, ap, af, ar, df, dr, dfd, drd, ftf, ftr)."""
    a = v[13]
    b = v[14]
    sp = math.sin(ph)
    cp = math.cos(ph)
    df = zc + a * sp - zf
    dr = zc - b * sp - zr
    cv = cp * vp
    dfd = vz + a * cv - vf
    drd = vz - b * cv - vr
    cf = v[7] if (v[6] != 0.0 and dfd <= 0.0) else v[4]
    cr = v[8] if (v[6] != 0.0 and drd <= 0.0) else v[5]
    sf = v[0] * df if v[2] == 0.0 else df * (v[0] + v[2] * df * df)
    sr = v[1] * dr if v[3] == 0.0 else dr * (v[1] + v[3] * dr * dr)
    gf = sf + cf * dfd - uf
    gr = sr + cr * drd - ur
    az = -(gf + gr) * inv_M
    ap = (b * gr - a * gf) * cp * inv_I
    ftf = v[9] * (zf - rf) + v[11] * (vf - vrf)
    ftr = v[10] * (zr - rr) + v[12] * (vr - vrr)
    af = (gf - ftf) * v[18]
    ar = (gr - ftr) * v[19]
    return az, ap, af, ar, df, dr, dfd, drd, ftf, ftr


_acc = _inline(_accelerations)


def _hermite(s: float) -> tuple[float, float, float, float, float, float, float, float]:
    s2 = s * s
    s3 = s2 * s
    return (
        2.0 * s3 - 3.0 * s2 + 1.0, -2.0 * s3 + 3.0 * s2, s3 - 2.0 * s2 + s, s3 - s2,
        6.0 * s2 - 6.0 * s, -6.0 * s2 + 6.0 * s, 3.0 * s2 - 4.0 * s + 1.0, 3.0 * s2 - 2.0 * s,
    )  # fmt: skip


_herm = _inline(_hermite)


def _road_at(c: tuple[float, ...], r: F64, h: float, inv_h: float) -> tuple[float, float, float, float]:
    return (
        c[0] * r[2] + c[1] * r[6] + h * (c[2] * r[4] + c[3] * r[8]),
        c[0] * r[3] + c[1] * r[7] + h * (c[2] * r[5] + c[3] * r[9]),
        (c[4] * r[2] + c[5] * r[6]) * inv_h + c[6] * r[4] + c[7] * r[8],
        (c[4] * r[3] + c[5] * r[7]) * inv_h + c[6] * r[5] + c[7] * r[9],
    )


_road = _inline(_road_at)


def _rk4(x: F64, uf: float, ur: float, road: tuple[float, ...], dt: float, v: F64, inv_M: float, inv_I: float) -> None:
    """One classical RK4 substep of length ``dt`` in place; ``road`` = (rf, rr, vrf, vrr) at t, t + dt/2, t + dt."""
    half = 0.5 * dt
    sixth = dt / 6.0
    zc, vz, ph, vp, zf, vf, zr, vr = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    a1 = _acc(zc, vz, ph, vp, zf, vf, zr, vr, uf, ur, road[0], road[1], road[2], road[3], v, inv_M, inv_I)
    p2 = (zc + half * vz, ph + half * vp, zf + half * vf, zr + half * vr)
    v2 = (vz + half * a1[0], vp + half * a1[1], vf + half * a1[2], vr + half * a1[3])
    a2 = _acc(p2[0], v2[0], p2[1], v2[1], p2[2], v2[2], p2[3], v2[3], uf, ur,
              road[4], road[5], road[6], road[7], v, inv_M, inv_I)  # fmt: skip
    p3 = (zc + half * v2[0], ph + half * v2[1], zf + half * v2[2], zr + half * v2[3])
    v3 = (vz + half * a2[0], vp + half * a2[1], vf + half * a2[2], vr + half * a2[3])
    a3 = _acc(p3[0], v3[0], p3[1], v3[1], p3[2], v3[2], p3[3], v3[3], uf, ur,
              road[4], road[5], road[6], road[7], v, inv_M, inv_I)  # fmt: skip
    p4 = (zc + dt * v3[0], ph + dt * v3[1], zf + dt * v3[2], zr + dt * v3[3])
    v4 = (vz + dt * a3[0], vp + dt * a3[1], vf + dt * a3[2], vr + dt * a3[3])
    a4 = _acc(p4[0], v4[0], p4[1], v4[1], p4[2], v4[2], p4[3], v4[3], uf, ur,
              road[8], road[9], road[10], road[11], v, inv_M, inv_I)  # fmt: skip
    x[0] = zc + sixth * (vz + 2.0 * (v2[0] + v3[0]) + v4[0])
    x[1] = vz + sixth * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0])
    x[2] = ph + sixth * (vp + 2.0 * (v2[1] + v3[1]) + v4[1])
    x[3] = vp + sixth * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1])
    x[4] = zf + sixth * (vf + 2.0 * (v2[2] + v3[2]) + v4[2])
    x[5] = vf + sixth * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2])
    x[6] = zr + sixth * (vr + 2.0 * (v2[3] + v3[3]) + v4[3])
    x[7] = vr + sixth * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3])


_step = _inline(_rk4)


def _plant_step(x: F64, uf: float, ur: float, r: F64, h: float, n: int, v: F64, inv_M: float, inv_I: float) -> None:
    """One plant step of length ``h`` (``n`` substeps), road by cubic Hermite from the ROAD row ``r``."""
    inv_h = 1.0 / h
    if n == 1:
        e = 0.125 * h
        mid = (
            0.5 * (r[2] + r[6]) + e * (r[4] - r[8]), 0.5 * (r[3] + r[7]) + e * (r[5] - r[9]),
            1.5 * (r[6] - r[2]) * inv_h - 0.25 * (r[4] + r[8]), 1.5 * (r[7] - r[3]) * inv_h - 0.25 * (r[5] + r[9]),
        )  # fmt: skip
        road = (r[2], r[3], r[4], r[5], mid[0], mid[1], mid[2], mid[3], r[6], r[7], r[8], r[9])
        _step(x, uf, ur, road, h, v, inv_M, inv_I)
        return
    dt = h / n
    for j in range(n):
        s0 = _road(_herm(j / n), r, h, inv_h)
        sm = _road(_herm((j + 0.5) / n), r, h, inv_h)
        s1 = _road(_herm((j + 1) / n), r, h, inv_h)
        road = (s0[0], s0[1], s0[2], s0[3], sm[0], sm[1], sm[2], sm[3], s1[0], s1[1], s1[2], s1[3])
        _step(x, uf, ur, road, dt, v, inv_M, inv_I)


_plant = _inline(_plant_step)


def _control(s: F64, c: F64, v: F64, z: F64, out: F64) -> tuple[float, float]:
    """:meth:`Controller.step_values` on the STATE row ``s``: the command, and its CONTROLLER_STATE row in ``out``.

    ``c``: the controller's constants (``CTL_*``); ``z``: its memory between steps, in place:
    ``[theta1, theta2, P1, Q1, P2, Q2, pf1, yf1, pf2, yf2, ref_set, t0, zc0, cz, ph0, cph,
    prev_zcd, prev_phd, prev_Fz, prev_Fphi, prev_k]``.
    """
    t, k, zc, zcd, ph, phd = s[0], s[1], s[2], s[3], s[4], s[5]
    df, dr, dfd, drd, zcdd, phdd, uf, ur = s[10], s[11], s[12], s[13], s[14], s[15], s[18], s[19]
    a, b, umax = v[13], v[14], v[15]
    k1, k2, k3, k4, h, ih, hg1, hg2, kap1, kap2 = c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10], c[11]
    lo1, hi1, lo2, hi2, dec, lam, T, inv_ab = c[12], c[13], c[14], c[15], c[16], c[17], c[18], c[21]
    mode = c[0]
    reg = c[1]
    cf = v[4]
    cr = v[5]
    if v[6] != 0.0:
        if dfd <= 0.0:
            cf = v[7]
        if drd <= 0.0:
            cr = v[8]
    Ff = (v[0] + v[2] * df * df) * df + cf * dfd
    Fr = (v[1] + v[3] * dr * dr) * dr + cr * drd
    Fz = Ff + Fr
    Fphi = a * Ff - b * Fr
    if z[10] == 0.0:
        z[10] = 1.0
        z[11], z[12], z[13], z[14], z[15] = t, zc, 3.0 * zc + zcd * T, ph, 3.0 * ph + phd * T
    tau = t - z[11]
    if tau < T:
        if tau < 0.0:
            tau = 0.0
        iT = 1.0 / T
        sr = tau * iT
        r = 1.0 - sr
        r2 = r * r
        g = z[12] + z[13] * sr
        zd = r2 * r * g
        zdd = r2 * (z[13] * r - 3.0 * g) * iT
        zddd = 6.0 * r * (g - z[13] * r) * iT * iT
        g = z[14] + z[15] * sr
        pd = r2 * r * g
        pdd = r2 * (z[15] * r - 3.0 * g) * iT
        pddd = 6.0 * r * (g - z[15] * r) * iT * iT
    else:
        zd = zdd = zddd = pd = pdd = pddd = 0.0
    e1 = zc - zd
    th1 = math.tanh(e1)
    e2 = zcd - zdd + k1 * th1
    e3 = ph - pd
    th3 = math.tanh(e3)
    e4 = phd - pdd + k3 * th3
    theta1 = z[0]
    theta2 = z[1]
    P1 = P2 = W1 = W2 = 0.0
    if mode == 3.0:  # skyhook
        c_sky = c[22]
        vp = math.cos(ph) * phd
        uf = -c_sky * (zcd + a * vp)
        ur = -c_sky * (zcd - b * vp)
        sat = 0.0
        if not -umax <= uf <= umax:
            sat = 1.0
            uf = umax if uf > umax else (-umax if uf < -umax else 0.0)
        if not -umax <= ur <= umax:
            sat = 1.0
            ur = umax if ur > umax else (-umax if ur < -umax else 0.0)
        u1 = uf + ur
        u2 = a * uf - b * ur
    elif mode != 0.0:
        u1a = uf + ur
        u2a = a * uf - b * ur
        p1 = u1a - Fz
        p2 = u2a - Fphi
        if mode == 1.0:
            n1 = theta1 + hg1 * p1 * e2
            n2 = theta2 + hg2 * p2 * e4
        else:
            pk = z[20]
            pzcd, pphd, pFz, pFphi = z[16], z[17], z[18], z[19]
            z[16], z[17], z[18], z[19], z[20] = zcd, phd, Fz, Fphi, k
            P1, Q1, P2, Q2 = z[2], z[3], z[4], z[5]
            if reg == 2.0 or k - pk == 1.0:
                if reg == 2.0:
                    pr1, pr2, y1, y2 = p1, p2, zcdd, phdd
                else:
                    pr1 = u1a - 0.5 * (pFz + Fz)
                    pr2 = u2a - 0.5 * (pFphi + Fphi)
                    y1 = (zcd - pzcd) * ih
                    y2 = (phd - pphd) * ih
                    if reg == 1.0:
                        pr1 = z[6] = lam * z[6] + (1.0 - lam) * pr1
                        y1 = z[7] = lam * z[7] + (1.0 - lam) * y1
                        pr2 = z[8] = lam * z[8] + (1.0 - lam) * pr2
                        y2 = z[9] = lam * z[9] + (1.0 - lam) * y2
                pp = dec * P1 + h * pr1 * pr1
                py = dec * Q1 + h * pr1 * y1
                if pp < math.inf and -math.inf < py < math.inf:
                    P1 = z[2] = pp
                    Q1 = z[3] = py
                pp = dec * P2 + h * pr2 * pr2
                py = dec * Q2 + h * pr2 * y2
                if pp < math.inf and -math.inf < py < math.inf:
                    P2 = z[4] = pp
                    Q2 = z[5] = py
            n1 = (theta1 + hg1 * (p1 * e2 + kap1 * Q1)) / (1.0 + hg1 * kap1 * P1)
            n2 = (theta2 + hg2 * (p2 * e4 + kap2 * Q2)) / (1.0 + hg2 * kap2 * P2)
        if lo1 <= n1 <= hi1:
            theta1 = n1
        elif n1 > hi1:
            theta1 = hi1
        elif n1 < lo1:
            theta1 = lo1
        if lo2 <= n2 <= hi2:
            theta2 = n2
        elif n2 > hi2:
            theta2 = hi2
        elif n2 < lo2:
            theta2 = lo2
        z[0] = theta1
        z[1] = theta2
        if mode == 2.0:
            W1 = P1 * theta1 - Q1
            W2 = P2 * theta2 - Q2
        u1 = Fz + (zddd - k1 * (1.0 - th1 * th1) * (zcd - zdd) - e1 - k2 * math.tanh(e2)) / theta1
        u2 = Fphi + (pddd - k3 * (1.0 - th3 * th3) * (phd - pdd) - e3 - k4 * math.tanh(e4)) / theta2
        uf = (b * u1 + u2) * inv_ab
        ur = (a * u1 - u2) * inv_ab
        sat = 0.0
        if not -umax <= uf <= umax:
            sat = 1.0
            uf = umax if uf > umax else (-umax if uf < -umax else 0.0)
        if not -umax <= ur <= umax:
            sat = 1.0
            ur = umax if ur > umax else (-umax if ur < -umax else 0.0)
        if sat != 0.0:
            u1 = uf + ur
            u2 = a * uf - b * ur
    else:
        uf = ur = u1 = u2 = sat = 0.0
    row = (t, k, theta1, theta2, e1, e2, e3, e4, zd, pd, 1.0 / theta1, 1.0 / theta2, zdd, pdd,
           u1, u2, Fz, Fphi, P1, P2, W1, W2, sat)  # fmt: skip
    for i in range(23):
        out[i] = row[i]
    return uf, ur


_ctl = _inline(_control)


def _state_row(
    x: F64, uf: float, ur: float, r: F64, k: int, h: float, v: F64, inv_M: float, inv_I: float, out: F64
) -> None:
    """The plant's STATE row at t_k (``PlantRunner.state_values``) into ``out``."""
    q = _acc(x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], uf, ur, r[2], r[3], r[4], r[5], v, inv_M, inv_I)
    row = (k * h, float(k), x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], q[4], q[5], q[6], q[7],
           q[0], q[1], q[8], q[9], uf, ur, r[2], r[3], r[4], r[5], 0.0, 0.0)  # fmt: skip
    for i in range(26):
        out[i] = row[i]


_row = _inline(_state_row)


def _closed_loop(
    veh: F64, ctl: F64, ints: I64, x0: F64, roads: F64, state: F64, cs: F64, cmd: F64, status: I64
) -> None:
    """Every scenario's closed loop in :mod:`halfcar_ros.core.simulation`'s order; ``status[s, 0]`` OK,
    DIVERGED or NAN_COMMAND, ``status[s, 1]`` the step it stopped at (rows beyond it are NaN)."""
    for s in range(veh.shape[0]):
        v = veh[s]
        c = ctl[s]
        n, k_pay, substeps = ints[s, 0], ints[s, 1], ints[s, 2]
        h = c[6]
        x = x0[s].copy()
        z = np.zeros(21)
        z[0], z[1], z[20] = c[19], c[20], -2.0
        uf = ur = 0.0
        inv_M, inv_I = v[16], v[17]
        status[s, 0] = OK
        status[s, 1] = n
        for k in range(n + 1):
            if k == k_pay:
                inv_M, inv_I = v[20], v[21]
            r = roads[s, k]
            _row(x, uf, ur, r, k, h, v, inv_M, inv_I, state[s, k])
            if k == n:
                break
            cu = _ctl(state[s, k], c, v, z, cs[s, k])
            uf, ur = cu[0], cu[1]
            cmd[s, k, 0] = uf
            cmd[s, k, 1] = ur
            if uf != uf or ur != ur:
                status[s, 0] = NAN_COMMAND
                status[s, 1] = k
                break
            lim = v[15]
            uf = lim if uf > lim else -lim if uf < -lim else uf
            ur = lim if ur > lim else -lim if ur < -lim else ur
            _plant(x, uf, ur, r, h, substeps, v, inv_M, inv_I)
            total = x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + x[6] + x[7]
            if not -DIVERGENCE_BOUND < total < DIVERGENCE_BOUND:
                status[s, 0] = DIVERGED
                status[s, 1] = k
                break
        stop = status[s, 1]
        if status[s, 0] != OK:
            state[s, stop + 1 :] = np.nan
            cs[s, stop + 1 :] = np.nan
            cmd[s, stop + 1 :] = np.nan


KernelFn = Callable[[F64, F64, I64, F64, F64, F64, F64, F64, I64], None]

#: The compiled kernel; the first call in a process compiles it or loads it from numba's cache.
closed_loop = cast(KernelFn, cast(Any, _jit)(_closed_loop))
