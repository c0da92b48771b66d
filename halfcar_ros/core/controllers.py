"""Controllers of the half-car: passive, conventional and composite adaptive backstepping, and skyhook.

MODEL.md sections 5 and 6 (seed eqs. 14-28, 41-51, 90), in the sampled-data form of MODEL.md
section 11; the gains and the regression default are chosen in MODEL.md section 12.  Skyhook
(MODEL.md section 6a) is the classic baseline suspension papers are compared against.

Use ``make_controller(params)`` and call ``Controller.step(state_row)`` once per step with the
``/halfcar/state`` row of step k (layout ``topics.STATE``).  It returns the command for step k,
``u_cmd = [u_f, u_r]`` [N] (held by the plant over [t_k, t_(k+1)], positive pushes the body up
and the wheel down), and the ``/halfcar/controller_state`` row (layout ``topics.CONTROLLER_STATE``).

The controller knows the springs, dampers and geometry (``params.vehicle``: its "known model"),
the measured state row (heave, pitch, travel and its rate, the accelerations for the
accelerometer regression, and the command the plant applied over the previous step) and the
bounds and initial estimates of M and I (``controller.*``).  It estimates ``theta_1 = 1/M`` and
``theta_2 = 1/I`` with the seed's constant moment arms, treating the plant's ``cos(phi)`` as model
error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from halfcar_ros.core.params import ALGORITHMS, LIVE_PARAMETERS, REGRESSIONS, Params
from halfcar_ros.topics import CONTROLLER_STATE, STATE, FloatArray

#: The leading STATE fields, in the order :meth:`Controller.step` unpacks them.
_STATE_HEAD = (
    "t", "k", "z_c", "z_c_dot", "phi", "phi_dot", "z_f", "z_f_dot", "z_r", "z_r_dot",
    "d_f", "d_r", "d_f_dot", "d_r_dot", "z_c_ddot", "phi_ddot", "F_tf", "F_tr", "u_f", "u_r",
)  # fmt: skip
if STATE.fields[: len(_STATE_HEAD)] != _STATE_HEAD:  # pragma: no cover - layout guard
    raise ImportError("topics.STATE changed; update controllers._STATE_HEAD")
_INF = math.inf

#: Order in which :meth:`Controller.step` assembles the CONTROLLER_STATE row.
_CS_ORDER = (
    "t", "k", "theta_1_hat", "theta_2_hat", "e_1", "e_2", "e_3", "e_4", "z_c_ref", "phi_ref",
    "M_hat", "I_hat", "z_c_ref_dot", "phi_ref_dot", "u_1", "u_2", "F_z", "F_phi",
    "P_1", "P_2", "W_1", "W_2", "saturated",
)  # fmt: skip
if CONTROLLER_STATE.fields[: len(_CS_ORDER)] != _CS_ORDER:  # pragma: no cover - layout guard
    raise ImportError("topics.CONTROLLER_STATE changed; update controllers._CS_ORDER")
_CS_PAD = (0.0,) * (CONTROLLER_STATE.size - len(_CS_ORDER))  # fields added later are published as 0

_PASSIVE, _CONVENTIONAL, _COMPOSITE, _SKYHOOK = (
    ALGORITHMS.index(a) for a in ("passive", "conventional", "composite", "skyhook")
)
_INCREMENT, _FILTERED, _ACCELEROMETER = (REGRESSIONS.index(r) for r in ("increment", "filtered", "accelerometer"))


def project(theta: float, stepped: float, lo: float, hi: float) -> float:
    """Discrete projection (eq. 25): ``stepped`` clipped to ``[lo, hi]``; NaN keeps ``theta``.

    ``theta`` is the estimate before the step (assumed inside ``[lo, hi]``), ``stepped`` the
    value after an unconstrained step.
    """
    if lo <= stepped <= hi:
        return stepped
    if stepped > hi:
        return hi
    if stepped < lo:
        return lo
    return theta


def backstepping(
    q: float, q_dot: float, q_d: float, q_d_dot: float, q_d_ddot: float, k_a: float, k_b: float
) -> tuple[float, float, float]:
    """One channel's errors and demanded acceleration: ``(e_1, e_2, v)`` with
    ``v = alpha_dot - e_1 - k_b tanh(e_2)``, so that eq. 22 reads ``u = F + v / theta_hat``.

    Reference implementation of what :meth:`Controller.step` does inline (MODEL section 6).
    """
    e_1 = q - q_d
    th = math.tanh(e_1)
    e_2 = q_dot - q_d_dot + k_a * th
    alpha_dot = q_d_ddot - k_a * (1.0 - th * th) * (q_dot - q_d_dot)
    return e_1, e_2, alpha_dot - e_1 - k_b * math.tanh(e_2)


class Controller:
    """Passive, conventional or composite adaptive backstepping, or skyhook controller (MODEL.md sections 6, 6a, 11).

    State between steps: the reference's start (set by the first row), the estimates, the
    regression integrals and the previous sample (for the increment/filtered regressions).
    The hot path (:meth:`step`) works on plain Python floats; :func:`backstepping`,
    :func:`project`, :func:`halfcar_ros.core.trajectory.reference` and
    :func:`halfcar_ros.core.allocation.allocate` are the same formulas, spelled out.
    """

    def __init__(self, params: Params) -> None:
        c = params.controller
        v = params.vehicle
        self.algorithm = c.algorithm
        self.regression = c.regression
        self._mode = ALGORITHMS.index(c.algorithm)
        self._reg = REGRESSIONS.index(c.regression)
        self.h = params.sim.dt
        #: Bounds of theta_1 = 1/M [1/kg] and theta_2 = 1/I [1/(kg m^2)].
        self.theta_1_bounds = (1.0 / c.M_max, 1.0 / c.M_min)
        self.theta_2_bounds = (1.0 / c.I_max, 1.0 / c.I_min)
        self._theta_0 = (1.0 / c.M_hat_0, 1.0 / c.I_hat_0)
        self.filter_pole = math.exp(-self.h / c.filter_tau)
        # the known model and the constants of the hot path, unpacked in one go by step()
        self._model = (
            v.k_f, v.k_r, v.k_nf, v.k_nr, v.c_f, v.c_r, v.c_f_comp, v.c_r_comp, v.damper_asymmetric,
            v.a, v.b, 1.0 / (v.a + v.b), v.u_max,
        )  # fmt: skip
        self._ref: tuple[float, float, float, float, float] | None = None
        self._tune(params)
        self.reset()

    def _tune(self, params: Params) -> None:
        """Take the gains, T_r and c_sky of ``params`` (the values :data:`LIVE_PARAMETERS` names)."""
        c = params.controller
        self.params = params
        self.k_1, self.k_2, self.k_3, self.k_4 = c.k_1, c.k_2, c.k_3, c.k_4
        self.gamma_1, self.gamma_2 = c.gamma_1, c.gamma_2
        self.kappa_1, self.kappa_2 = c.kappa_1, c.kappa_2
        self.T_r = c.T_r
        self.c_sky = c.c_sky
        #: Per-step decay of P, Q (forgetting).
        self.decay = math.exp(-c.forgetting * self.h)
        self._gains = (
            c.k_1, c.k_2, c.k_3, c.k_4, self.h, 1.0 / self.h,
            self.h * c.gamma_1, self.h * c.gamma_2, c.kappa_1, c.kappa_2,
            *self.theta_1_bounds, *self.theta_2_bounds, self.decay, self.filter_pole,
        )  # fmt: skip

    def retune(self, params: Params) -> None:
        """Continue the run with the gains, T_r and c_sky of ``params`` (a live change between two steps).

        Everything else must be the run's: ValueError names what differs.  The estimates, the
        regression data and the reference's start (t_0 and the state there) are kept; a new T_r
        re-times the reference from that start, as if the run had begun with it.
        """
        current = self.params.flat()
        differing = [n for n, value in params.flat().items() if n not in LIVE_PARAMETERS and value != current[n]]
        if differing:
            raise ValueError(f"retune: only {', '.join(LIVE_PARAMETERS)} may change; {', '.join(differing)} differ")
        old_T, new_T = self.T_r, params.controller.T_r
        if self._ref is not None and new_T != old_T:
            t_0, z_0, c_z, phi_0, c_phi = self._ref
            # c = 3 q(0) + q_dot(0) T_r (trajectory.reference): the same start velocities over the new T_r
            self._ref = (t_0, z_0, 3.0 * z_0 + (c_z - 3.0 * z_0) / old_T * new_T,
                         phi_0, 3.0 * phi_0 + (c_phi - 3.0 * phi_0) / old_T * new_T)  # fmt: skip
        self._tune(params)

    def reset(self) -> None:
        """Forget everything: the next ``step`` starts a new reference from its row."""
        self.theta_1_hat, self.theta_2_hat = self._theta_0
        self.P_1 = self.Q_1 = self.P_2 = self.Q_2 = 0.0
        self._pf_1 = self._yf_1 = self._pf_2 = self._yf_2 = 0.0
        self._ref = None  # t_0, z_c(0), c_z, phi(0), c_phi
        # z_c_dot, phi_dot, F_z, F_phi and k of the previous row (increment and filtered regressions)
        self._prev: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, -2.0)

    @property
    def M_hat(self) -> float:
        """Current mass estimate 1/theta_1_hat [kg]."""
        return 1.0 / self.theta_1_hat

    @property
    def I_hat(self) -> float:
        """Current inertia estimate 1/theta_2_hat [kg m^2]."""
        return 1.0 / self.theta_2_hat

    def suspension_forces(self, d_f: float, d_r: float, d_f_dot: float, d_r_dot: float) -> tuple[float, float]:
        """Front and rear spring + damper force [N] (tension positive) of the controller's known model."""
        kf, kr, knf, knr, cf, cr, cfc, crc, asym = self._model[:9]
        if asym:
            cf = cf if d_f_dot > 0.0 else cfc
            cr = cr if d_r_dot > 0.0 else crc
        return kf * d_f + knf * d_f**3 + cf * d_f_dot, kr * d_r + knr * d_r**3 + cr * d_r_dot

    def step(self, state_row: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Command ``[u_f, u_r]`` [N] for the step of ``state_row`` and its CONTROLLER_STATE row.

        ``state_row`` is a STATE row (``topics.STATE`` order).  Both returned arrays are new.
        """
        uf, ur, cs = self.step_values(state_row.tolist())
        u_cmd = np.empty(2)
        u_cmd[0] = uf
        u_cmd[1] = ur
        return u_cmd, np.array(cs)

    def step_values(self, s: Sequence[float]) -> tuple[float, float, tuple[float, ...]]:
        """:meth:`step` on plain Python floats (the offline loop's hot path): ``(u_f, u_r, controller-state row)``."""
        t, k, zc, zcd, ph, phd, _, _, _, _, df, dr, dfd, drd, zcdd, phdd, _, _, uf, ur = s[:20]
        kf, kr, knf, knr, cf, cr, cfc, crc, asym, a, b, inv_ab, umax = self._model
        k1, k2, k3, k4, h, ih, hg1, hg2, kap1, kap2, lo1, hi1, lo2, hi2, dec, lam = self._gains

        # known suspension model -> F_z, F_phi (MODEL section 5)
        if asym:
            if dfd <= 0.0:
                cf = cfc
            if drd <= 0.0:
                cr = crc
        Ff = (kf + knf * df * df) * df + cf * dfd
        Fr = (kr + knr * dr * dr) * dr + cr * drd
        Fz = Ff + Fr
        Fphi = a * Ff - b * Fr

        # reference (eq. 90, see trajectory.reference), started at the first row
        ref = self._ref
        if ref is None:
            T = self.T_r
            ref = self._ref = (t, zc, 3.0 * zc + zcd * T, ph, 3.0 * ph + phd * T)
        T = self.T_r
        tau = t - ref[0]
        if tau < T:
            if tau < 0.0:
                tau = 0.0
            iT = 1.0 / T
            sr = tau * iT
            r = 1.0 - sr
            r2 = r * r
            g = ref[1] + ref[2] * sr
            zd = r2 * r * g
            zdd = r2 * (ref[2] * r - 3.0 * g) * iT
            zddd = 6.0 * r * (g - ref[2] * r) * iT * iT
            g = ref[3] + ref[4] * sr
            pd = r2 * r * g
            pdd = r2 * (ref[4] * r - 3.0 * g) * iT
            pddd = 6.0 * r * (g - ref[4] * r) * iT * iT
        else:
            zd = zdd = zddd = pd = pdd = pddd = 0.0

        # errors (MODEL section 6)
        e1 = zc - zd
        th1 = math.tanh(e1)
        e2 = zcd - zdd + k1 * th1
        e3 = ph - pd
        th3 = math.tanh(e3)
        e4 = phd - pdd + k3 * th3

        mode = self._mode
        theta1 = self.theta_1_hat
        theta2 = self.theta_2_hat
        P1 = P2 = W1 = W2 = 0.0
        if mode == _SKYHOOK:
            # ideal skyhook per corner: u = -c_sky (vertical velocity of the body over the axle,
            # z_c_dot + a cos(phi) phi_dot in front), saturated (eq. 11); MODEL section 6a
            c_sky = self.c_sky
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
        elif mode != _PASSIVE:
            u1a = uf + ur
            u2a = a * uf - b * ur
            p1 = u1a - Fz  # p just before t_k: applied input of the previous step, force at t_k
            p2 = u2a - Fphi
            if mode == _CONVENTIONAL:
                n1 = theta1 + hg1 * p1 * e2
                n2 = theta2 + hg2 * p2 * e4
            else:
                # regression data (pr, y) of y = theta pr
                reg = self._reg
                prev = self._prev
                self._prev = (zcd, phd, Fz, Fphi, k)
                P1 = self.P_1
                Q1 = self.Q_1
                P2 = self.P_2
                Q2 = self.Q_2
                if reg == _ACCELEROMETER or k - prev[4] == 1.0:
                    if reg == _ACCELEROMETER:
                        pr1 = p1
                        pr2 = p2
                        y1 = zcdd
                        y2 = phdd
                    else:
                        pr1 = u1a - 0.5 * (prev[2] + Fz)
                        pr2 = u2a - 0.5 * (prev[3] + Fphi)
                        y1 = (zcd - prev[0]) * ih
                        y2 = (phd - prev[1]) * ih
                        if reg == _FILTERED:
                            pr1 = self._pf_1 = lam * self._pf_1 + (1.0 - lam) * pr1
                            y1 = self._yf_1 = lam * self._yf_1 + (1.0 - lam) * y1
                            pr2 = self._pf_2 = lam * self._pf_2 + (1.0 - lam) * pr2
                            y2 = self._yf_2 = lam * self._yf_2 + (1.0 - lam) * y2
                    # a sample that would make P or Q non-finite (inf, NaN) is skipped: it cannot poison them
                    pp = dec * P1 + h * pr1 * pr1
                    py = dec * Q1 + h * pr1 * y1
                    if pp < _INF and -_INF < py < _INF:
                        P1 = self.P_1 = pp
                        Q1 = self.Q_1 = py
                    pp = dec * P2 + h * pr2 * pr2
                    py = dec * Q2 + h * pr2 * y2
                    if pp < _INF and -_INF < py < _INF:
                        P2 = self.P_2 = pp
                        Q2 = self.Q_2 = py
                # eq. 28, semi-implicit in W = P theta - Q
                n1 = (theta1 + hg1 * (p1 * e2 + kap1 * Q1)) / (1.0 + hg1 * kap1 * P1)
                n2 = (theta2 + hg2 * (p2 * e4 + kap2 * Q2)) / (1.0 + hg2 * kap2 * P2)
            # projection (eq. 25, see project()): clip; NaN keeps the old value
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
            self.theta_1_hat = theta1
            self.theta_2_hat = theta2
            if mode == _COMPOSITE:
                W1 = P1 * theta1 - Q1
                W2 = P2 * theta2 - Q2

            # control law (eq. 22) per channel, allocation (eqs. 50-51), saturation (eq. 11)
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
            if sat:
                u1 = uf + ur
                u2 = a * uf - b * ur
        else:
            uf = ur = u1 = u2 = sat = 0.0

        return uf, ur, (
            t, k, theta1, theta2, e1, e2, e3, e4, zd, pd,
            1.0 / theta1, 1.0 / theta2, zdd, pdd, u1, u2, Fz, Fphi,
            P1, P2, W1, W2, sat, *_CS_PAD,
        )  # fmt: skip


def make_controller(params: Params) -> Controller:
    """The controller selected by ``params.controller.algorithm`` (passive, conventional, composite, skyhook)."""
    return Controller(params)
