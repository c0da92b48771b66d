"""The half-car plant: MODEL.md sections 1-3 with exact geometry, and its fixed-step RK4 runner.

State ``x = [z_c, z_c_dot, phi, phi_dot, z_f, z_f_dot, z_r, z_r_dot]`` (MODEL.md section 1),
deviations from static equilibrium in SI units; ``road4 = (z_rf, z_rr, z_rf_dot, z_rr_dot)`` is
the road under the front and rear tyre.  The pitch equation uses the ``cos(phi)`` moment arms
that match the ``sin(phi)`` travel, so the energy balance of MODEL.md section 3 holds
(:meth:`HalfCarPlant.energy`, :meth:`HalfCarPlant.power_terms`).  The actuator forces are clipped
to ``[-u_max, u_max]`` whatever is commanded; a NaN command is refused (``ValueError``).

:class:`PlantRunner` steps it with the command held (zero-order) over [t_k, t_(k+1)] and the road
row interpolated inside the step (cubic Hermite).  Its :meth:`~PlantRunner.state_row` at t_k
reports x(t_k) and, as ``u_f, u_r``, the applied command of the previous step, with the
accelerations and tyre forces evaluated with it: the timing convention of doc/topics.md.  The
inner loop is generated Python on plain floats (numpy only at the API edges), because the plant
step is on the lockstep graph's critical path; ``scripts/bench_plant.py`` prints its cost.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from halfcar_ros.core.params import Params, VehicleParams
from halfcar_ros.topics import ROAD

FloatArray = npt.NDArray[np.float64]
_ROAD_SIZE = ROAD.size

#: Names of the 8 state components, MODEL.md order.
STATE_NAMES: tuple[str, ...] = ("z_c", "z_c_dot", "phi", "phi_dot", "z_f", "z_f_dot", "z_r", "z_r_dot")

#: The sum of the state components (SI: m, m/s, rad, rad/s) beyond this, or not finite, means the
#: integration diverged.  The displacements are absolute, so they follow the road's own height (a
#: CSV road may climb hundreds of metres); 1e6 is far beyond any road and any vehicle's speeds,
#: and an unstable RK4 step grows exponentially, so it still stops a few steps after it starts.
#: The sum, not each component, to keep the check at one ``sum`` per step (doc/performance.md).
DIVERGENCE_BOUND = 1.0e6


class PlantDivergedError(ValueError):
    """The state's sum left :data:`DIVERGENCE_BOUND` or became non-finite: the parameters make the model or
    RK4 at this step size unstable.  Raised by :meth:`PlantRunner.advance_values`; the step is undone."""


# (z_c, vz, phi, vphi, z_f, vf, z_r, vr, u_f, u_r, z_rf, z_rr, v_rf, v_rr) -> (a_zc, a_phi, a_zf, a_zr)
AccelFn = Callable[
    [float, float, float, float, float, float, float, float, float, float, float, float, float, float],
    tuple[float, float, float, float],
]
State8 = tuple[float, float, float, float, float, float, float, float]
StepFn = Callable[[State8, float, float, Sequence[float]], State8]
RowFn = Callable[[State8, float, float, Sequence[float], int, float, float, float], tuple[float, ...]]


@dataclass(frozen=True)
class PowerTerms:
    """The power flows of MODEL.md section 3 [W]; ``dE/dt = p_act - p_damp - p_tyre_damp + p_road``."""

    p_act: float  #: actuator mechanical power u_f d_f_dot + u_r d_r_dot (+ = actuator supplies energy)
    p_damp: float  #: suspension damper dissipation F_df d_f_dot + F_dr d_r_dot (>= 0)
    p_tyre_damp: float  #: tyre damper dissipation c_tf (z_f_dot - z_rf_dot)^2 + c_tr (...)^2 (>= 0)
    p_road: float  #: work rate of the road on the tyres -(F_tf z_rf_dot + F_tr z_rr_dot)

    @property
    def dE_dt(self) -> float:
        """Right-hand side of the energy balance [W]."""
        return self.p_act - self.p_damp - self.p_tyre_damp + self.p_road


def _hermite_coefficients(s: float) -> tuple[float, float, float, float, float, float, float, float]:
    """Cubic Hermite basis on the unit interval at ``s``: value and d/ds weights of (y0, y1, m0, m1)."""
    s2 = s * s
    s3 = s2 * s
    return (
        2.0 * s3 - 3.0 * s2 + 1.0,  # h00
        -2.0 * s3 + 3.0 * s2,  # h01
        s3 - 2.0 * s2 + s,  # h10
        s3 - s2,  # h11
        6.0 * s2 - 6.0 * s,  # h00'
        -6.0 * s2 + 6.0 * s,  # h01'
        3.0 * s2 - 4.0 * s + 1.0,  # h10'
        3.0 * s2 - 2.0 * s,  # h11'
    )


def hermite_road(road_row: Sequence[float], s: float, h: float) -> tuple[float, float, float, float]:
    """Road4 at the fraction ``s`` in [0, 1] of step k from a ROAD row (values + rates at both ends).

    The cubic Hermite polynomial matches value and rate at t_k and t_k + h; its error is
    ``f''''(xi)/24 (t - t_k)^2 (t - t_k - h)^2`` in value (at most ``h^4 max|f''''| / 384``, at mid-step).
    """
    _, _, zf0, zr0, vf0, vr0, zf1, zr1, vf1, vr1 = (float(v) for v in road_row)
    h00, h01, h10, h11, d00, d01, d10, d11 = _hermite_coefficients(s)
    return (
        h00 * zf0 + h01 * zf1 + h * (h10 * vf0 + h11 * vf1),
        h00 * zr0 + h01 * zr1 + h * (h10 * vr0 + h11 * vr1),
        (d00 * zf0 + d01 * zf1) / h + d10 * vf0 + d11 * vf1,
        (d00 * zr0 + d01 * zr1) / h + d10 * vr0 + d11 * vr1,
    )


_ACCEL_TEMPLATE = """\
sp = sin({P})
cp = cos({P})
df = {Z} + {a} * sp - {F}
dr = {Z} - {b} * sp - {R}
cv = cp * {VP}
dfd = {VZ} + {a} * cv - {VF}
drd = {VZ} - {b} * cv - {VR}
gf = {spring_f} + {damper_f} - uf
gr = {spring_r} + {damper_r} - ur
{AZ} = -(gf + gr) * {inv_M}
{AP} = ({b} * gr - {a} * gf) * cp * {inv_I}
ftf = {k_tf} * ({F} - {RF}) + {c_tf} * ({VF} - {VRF})
ftr = {k_tr} * ({R} - {RR}) + {c_tr} * ({VR} - {VRR})
{AF} = (gf - ftf) * {inv_mf}
{AR} = (gr - ftr) * {inv_mr}
"""


def _accel_source(v: VehicleParams, **names: str) -> str:
    """Python source of the equations of motion (MODEL.md section 3) for one evaluation.

    This template is the single definition of the plant's accelerations: :func:`_make_accelerations`,
    :func:`_make_stepper` and :func:`_make_row_values` generate their code from it, with the vehicle constants as
    literals (``repr`` of a float round-trips exactly) and the linear spring / symmetric damper
    specialised when the cubic term is 0 / the damper symmetric, so the inner loop does only the
    arithmetic it needs.  ``gf``, ``gr`` are the net forces of the suspension on the wheel
    (spring + damper - actuator) [N].
    """

    def spring(k: float, kn: float, d: str) -> str:
        return f"{k!r} * {d}" if kn == 0.0 else f"{d} * ({k!r} + {kn!r} * {d} * {d})"

    def damper(c: float, c_comp: float, dd: str) -> str:
        if not v.damper_asymmetric or c == c_comp:
            return f"{c!r} * {dd}"
        return f"({c!r} if {dd} > 0.0 else {c_comp!r}) * {dd}"

    consts = {
        "a": repr(v.a),
        "b": repr(v.b),
        "inv_M": repr(1.0 / v.M),
        "inv_I": repr(1.0 / v.I),
        "inv_mf": repr(1.0 / v.m_f),
        "inv_mr": repr(1.0 / v.m_r),
        "k_tf": repr(v.k_tf),
        "k_tr": repr(v.k_tr),
        "c_tf": repr(v.c_tf),
        "c_tr": repr(v.c_tr),
        "spring_f": spring(v.k_f, v.k_nf, "df"),
        "spring_r": spring(v.k_r, v.k_nr, "dr"),
        "damper_f": damper(v.c_f, v.c_f_comp, "dfd"),
        "damper_r": damper(v.c_r, v.c_r_comp, "drd"),
    }
    return _ACCEL_TEMPLATE.format(**consts, **names)


def _compile(source: str, name: str) -> Callable[..., Any]:
    namespace: dict[str, Any] = {"sin": math.sin, "cos": math.cos}
    exec(compile(source, f"<halfcar_ros.core.plant.{name}>", "exec"), namespace)
    return cast(Callable[..., Any], namespace[name])


def _indent(text: str, spaces: int) -> str:
    pad = " " * spaces
    return "".join(pad + line + "\n" for line in text.splitlines())


def _make_accelerations(v: VehicleParams) -> AccelFn:
    """``acc(z_c, z_c_dot, phi, phi_dot, z_f, z_f_dot, z_r, z_r_dot, u_f, u_r, z_rf, z_rr, z_rf_dot, z_rr_dot)
    -> (z_c_ddot, phi_ddot, z_f_ddot, z_r_ddot)``, floats only; the command is used as given."""
    body = _accel_source(
        v, Z="zc", VZ="vz", P="ph", VP="vp", F="zf", VF="vf", R="zr", VR="vr",
        RF="rf", RR="rr", VRF="vrf", VRR="vrr", AZ="az", AP="ap", AF="af", AR="ar",
    )  # fmt: skip
    source = (
        "def accelerations(zc, vz, ph, vp, zf, vf, zr, vr, uf, ur, rf, rr, vrf, vrr):\n"
        + _indent(body, 4)
        + "    return (az, ap, af, ar)\n"
    )
    return cast(AccelFn, _compile(source, "accelerations"))


def _make_row_values(v: VehicleParams) -> RowFn:
    """``values(x, u_f, u_r, road_row, k, h, command_age, passive_fallback)`` -> the STATE row as a
    tuple of floats (field order of :data:`halfcar_ros.topics.STATE`), generated from
    :func:`_accel_source` like the stepper."""
    body = _accel_source(
        v, Z="zc", VZ="vz", P="ph", VP="vp", F="zf", VF="vf", R="zr", VR="vr",
        RF="rf", RR="rr", VRF="vrf", VRR="vrr", AZ="az", AP="ap", AF="af", AR="ar",
    )  # fmt: skip
    source = (
        "def row_values(x, uf, ur, r, k, h, age, fallback):\n"
        "    zc, vz, ph, vp, zf, vf, zr, vr = x\n"
        "    rf = r[2]\n    rr = r[3]\n    vrf = r[4]\n    vrr = r[5]\n"
        + _indent(body, 4)
        + "    return (k * h, float(k), zc, vz, ph, vp, zf, vf, zr, vr, df, dr, dfd, drd, az, ap, ftf, ftr,\n"
        "            uf, ur, rf, rr, vrf, vrr, float(age), float(fallback))\n"
    )
    return cast(RowFn, _compile(source, "row_values"))


def _make_stepper(v: VehicleParams, h: float, substeps: int) -> StepFn:
    """One plant step of length ``h``: ``substeps`` classical RK4 substeps, road by cubic Hermite.

    ``step(x, u_f, u_r, road)`` with ``road`` the 10 ROAD-row values (``t, k`` then the road at both
    ends of the step); the command must already be saturated.  The four stages are inlined
    (generated from :func:`_accel_source`); floats only.
    """
    n = substeps
    dt = h / n
    half = repr(0.5 * dt)
    full = repr(dt)
    sixth = repr(dt / 6.0)
    stages = []
    pos = ("zc", "ph", "zf", "zr")
    vel = ("vz", "vp", "vf", "vr")

    # stage s: positions P{s}_*, velocities V{s}_*, accelerations A{s}_*, road of the stage;
    # stage 1 reads the state itself (P1zc is zc, ...).
    def P(stage: int, name: str) -> str:
        return name if stage == 1 else f"P{stage}{name}"

    def V(stage: int, name: str) -> str:
        return name if stage == 1 else f"V{stage}{name}"

    for s, (coef, road) in enumerate((("", "0"), (half, "m"), (half, "m"), (full, "1")), start=1):
        if s > 1:
            stages.append(
                "\n".join(
                    f"{P(s, p)} = {p} + {coef} * {V(s - 1, q)}\n{V(s, q)} = {q} + {coef} * A{s - 1}{q}"
                    for p, q in zip(pos, vel, strict=True)
                )
            )
        stages.append(
            _accel_source(
                v,
                Z=P(s, "zc"),
                VZ=V(s, "vz"),
                P=P(s, "ph"),
                VP=V(s, "vp"),
                F=P(s, "zf"),
                VF=V(s, "vf"),
                R=P(s, "zr"),
                VR=V(s, "vr"),
                RF=f"rf{road}",
                RR=f"rr{road}",
                VRF=f"vrf{road}",
                VRR=f"vrr{road}",
                AZ=f"A{s}vz",
                AP=f"A{s}vp",
                AF=f"A{s}vf",
                AR=f"A{s}vr",
            )
        )
    update = "\n".join(
        f"{p} += {sixth} * ({q} + 2.0 * (V2{q} + V3{q}) + V4{q})\n"
        f"{q} += {sixth} * (A1{q} + 2.0 * (A2{q} + A3{q}) + A4{q})"
        for p, q in zip(pos, vel, strict=True)
    )
    rk4 = "\n".join(stages) + "\n" + update
    inv_h = repr(1.0 / h)
    hh = repr(h)
    eighth_h = repr(0.125 * h)
    head = (
        "def step(x, uf, ur, r):\n"
        "    zc, vz, ph, vp, zf, vf, zr, vr = x\n"
        "    t_, k_, rf0, rr0, vrf0, vrr0, rf1, rr1, vrf1, vrr1 = r\n"
    )
    if n == 1:
        source = (
            head
            + f"    rfm = 0.5 * (rf0 + rf1) + {eighth_h} * (vrf0 - vrf1)\n"
            + f"    rrm = 0.5 * (rr0 + rr1) + {eighth_h} * (vrr0 - vrr1)\n"
            + f"    vrfm = 1.5 * (rf1 - rf0) * {inv_h} - 0.25 * (vrf0 + vrf1)\n"
            + f"    vrrm = 1.5 * (rr1 - rr0) * {inv_h} - 0.25 * (vrr0 + vrr1)\n"
            + _indent(rk4, 4)
            + "    return (zc, vz, ph, vp, zf, vf, zr, vr)\n"
        )
        return cast(StepFn, _compile(source, "step"))
    # general substeps: Hermite weights at the stage times j/n and (j + 1/2)/n, evaluated per step
    fractions = [(j / n, (j + 0.5) / n, (j + 1) / n) for j in range(n)]
    coeffs = [tuple(_hermite_coefficients(s) for s in trio) for trio in fractions]
    road_eval = []
    for tag, idx in (("0", 0), ("m", 1), ("1", 2)):
        road_eval.append(
            f"c = C[{idx}]\n"
            f"rf{tag} = c[0] * RF0 + c[1] * RF1 + {hh} * (c[2] * VF0 + c[3] * VF1)\n"
            f"rr{tag} = c[0] * RR0 + c[1] * RR1 + {hh} * (c[2] * VR0 + c[3] * VR1)\n"
            f"vrf{tag} = (c[4] * RF0 + c[5] * RF1) * {inv_h} + c[6] * VF0 + c[7] * VF1\n"
            f"vrr{tag} = (c[4] * RR0 + c[5] * RR1) * {inv_h} + c[6] * VR0 + c[7] * VR1"
        )
    source = (
        "def make(COEFFS):\n"
        "    def step(x, uf, ur, r):\n"
        "        zc, vz, ph, vp, zf, vf, zr, vr = x\n"
        "        t_, k_, RF0, RR0, VF0, VR0, RF1, RR1, VF1, VR1 = r\n"
        "        for C in COEFFS:\n"
        + _indent("\n".join(road_eval), 12)
        + _indent(rk4, 12)
        + "        return (zc, vz, ph, vp, zf, vf, zr, vr)\n"
        "    return step\n"
    )
    return cast(StepFn, _compile(source, "make")(coeffs))


def _as_floats(values: Sequence[float] | FloatArray, size: int, what: str) -> list[float]:
    out = values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]
    if len(out) != size:
        raise ValueError(f"{what}: expected {size} values, got {len(out)}")
    return out


class HalfCarPlant:
    """The 8-state half-car of MODEL.md sections 1-3 (exact geometry, optional cubic spring and
    asymmetric damper, actuator saturation).  Array-in / array-out API for analysis and tests;
    :class:`PlantRunner` is the fast stepping loop built on the same equations.
    """

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self.u_max = vehicle.u_max
        self._acc = _make_accelerations(vehicle)

    def saturate(self, u: float) -> float:
        """``u`` clipped to ``[-u_max, u_max]`` [N]; NaN raises ``ValueError``."""
        if u != u:
            raise ValueError("actuator command is NaN")
        lim = self.u_max
        return lim if u > lim else -lim if u < -lim else float(u)

    def derivatives(
        self, x: Sequence[float] | FloatArray, u_f: float, u_r: float, road4: Sequence[float] | FloatArray
    ) -> FloatArray:
        """dx/dt (8,) at state ``x`` with commanded forces ``u_f, u_r`` [N] (saturated here) on ``road4``."""
        zc, vz, ph, vp, zf, vf, zr, vr = _as_floats(x, 8, "state")
        rf, rr, vrf, vrr = _as_floats(road4, 4, "road4")
        az, ap, af, ar = self._acc(
            zc, vz, ph, vp, zf, vf, zr, vr, self.saturate(u_f), self.saturate(u_r), rf, rr, vrf, vrr
        )
        return np.array([vz, az, vp, ap, vf, af, vr, ar], dtype=np.float64)

    def travel(self, x: Sequence[float] | FloatArray) -> tuple[float, float, float, float]:
        """Suspension travel and rate ``(d_f, d_r, d_f_dot, d_r_dot)`` [m, m/s], positive = extension."""
        zc, vz, ph, vp, zf, vf, zr, vr = _as_floats(x, 8, "state")
        v = self.vehicle
        sp, cp = math.sin(ph), math.cos(ph)
        return (zc + v.a * sp - zf, zc - v.b * sp - zr, vz + v.a * cp * vp - vf, vz - v.b * cp * vp - vr)

    def suspension_forces(self, x: Sequence[float] | FloatArray) -> tuple[float, float, float, float]:
        """Spring and damper forces ``(F_sf, F_df, F_sr, F_dr)`` [N], tension positive."""
        v = self.vehicle
        df, dr, dfd, drd = self.travel(x)
        cf = v.c_f if (dfd > 0.0 or not v.damper_asymmetric) else v.c_f_comp
        cr = v.c_r if (drd > 0.0 or not v.damper_asymmetric) else v.c_r_comp
        return (v.k_f * df + v.k_nf * df**3, cf * dfd, v.k_r * dr + v.k_nr * dr**3, cr * drd)

    def tyre_forces(self, x: Sequence[float] | FloatArray, road4: Sequence[float] | FloatArray) -> tuple[float, float]:
        """Dynamic tyre forces ``(F_tf, F_tr)`` [N], positive = tyre unloading (MODEL.md section 2)."""
        _, _, _, _, zf, vf, zr, vr = _as_floats(x, 8, "state")
        rf, rr, vrf, vrr = _as_floats(road4, 4, "road4")
        v = self.vehicle
        return (v.k_tf * (zf - rf) + v.c_tf * (vf - vrf), v.k_tr * (zr - rr) + v.c_tr * (vr - vrr))

    def energy(self, x: Sequence[float] | FloatArray, road4: Sequence[float] | FloatArray) -> float:
        """Mechanical energy E [J] of MODEL.md section 3 (kinetic + suspension springs + tyre springs).

        Gravity is absent because the state is a deviation from static equilibrium.
        """
        _, vz, _, vp, zf, vf, zr, vr = _as_floats(x, 8, "state")
        rf, rr, _, _ = _as_floats(road4, 4, "road4")
        v = self.vehicle
        df, dr, _, _ = self.travel(x)
        return (
            0.5 * (v.M * vz * vz + v.I * vp * vp + v.m_f * vf * vf + v.m_r * vr * vr)
            + 0.5 * v.k_f * df**2
            + 0.25 * v.k_nf * df**4
            + 0.5 * v.k_r * dr**2
            + 0.25 * v.k_nr * dr**4
            + 0.5 * v.k_tf * (zf - rf) ** 2
            + 0.5 * v.k_tr * (zr - rr) ** 2
        )

    def power_terms(
        self, x: Sequence[float] | FloatArray, u_f: float, u_r: float, road4: Sequence[float] | FloatArray
    ) -> PowerTerms:
        """The power flows of MODEL.md section 3 [W] at state ``x`` with (saturated) command and road."""
        _, _, _, _, _, vf, _, vr = _as_floats(x, 8, "state")
        _, _, vrf, vrr = _as_floats(road4, 4, "road4")
        v = self.vehicle
        uf, ur = self.saturate(u_f), self.saturate(u_r)
        _, _, dfd, drd = self.travel(x)
        _, fdf, _, fdr = self.suspension_forces(x)
        ftf, ftr = self.tyre_forces(x, road4)
        return PowerTerms(
            p_act=uf * dfd + ur * drd,
            p_damp=fdf * dfd + fdr * drd,
            p_tyre_damp=v.c_tf * (vf - vrf) ** 2 + v.c_tr * (vr - vrr) ** 2,
            p_road=-(ftf * vrf + ftr * vrr),
        )


class PlantRunner:
    """The plant node's whole logic: the state, the held command, and the fixed-step RK4 integration.

    Shared by the offline closed loop (:mod:`halfcar_ros.core.simulation`) and the plant node.
    Usage per step k::

        row = runner.state_row(road_row_k)     # STATE row at t_k (command of the previous step)
        runner.advance(u_cmd_k, road_row_k)    # integrate [t_k, t_(k+1)] with u_cmd_k held

    ``road_row_k`` is the ROAD row of step k (:meth:`halfcar_ros.core.road_profile.RoadProfile.row`): road
    value and rate at t_k and at t_(k+1).  Inside the step the road is the cubic Hermite polynomial
    through those (exact for a cubic road; error <= h^4 max|z''''|/384 otherwise), sampled at the RK4
    stage times of each of the ``sim.substeps`` substeps.

    Payload step (MODEL.md section 3a): from step ``k_p`` = ``vehicle.payload_step_index(h)`` on, the
    state row and the integration use the loaded body (``M + payload_dM``, ``I + payload_dI``); the
    state itself is continuous across the switch.  Nothing outside the plant is told.
    """

    def __init__(self, params: Params) -> None:
        self.params = params
        self.plant = HalfCarPlant(params.vehicle)
        self.h = params.sim.dt
        self.substeps = params.sim.substeps
        self._step = _make_stepper(params.vehicle, self.h, self.substeps)
        self._row = _make_row_values(params.vehicle)
        self._umax = params.vehicle.u_max
        #: the payload step (MODEL.md section 3a): from step ``payload_step`` on, the loaded equations
        self.payload_step = params.vehicle.payload_step_index(self.h)
        self._loaded: tuple[StepFn, RowFn] | None = None
        if params.vehicle.has_payload_step:
            loaded = params.vehicle.loaded()
            self._loaded = (_make_stepper(loaded, self.h, self.substeps), _make_row_values(loaded))
        init = params.initial.as_tuple()
        self._x: State8 = (init[0], init[1], init[2], init[3], init[4], init[5], init[6], init[7])
        self._k = 0
        self._uf = 0.0
        self._ur = 0.0
        if self.payload_step == 0:
            self._take_payload()

    def _take_payload(self) -> None:
        """Switch to the loaded body's equations; the state (positions, velocities) is unchanged."""
        if self._loaded is not None:
            self._step, self._row = self._loaded
            self._loaded = None

    @property
    def k(self) -> int:
        """Current step index (the state is x(t_k))."""
        return self._k

    @property
    def t(self) -> float:
        """Current time t_k = k h [s]."""
        return self._k * self.h

    @property
    def x(self) -> FloatArray:
        """Current state (8,), MODEL.md order (a copy)."""
        return np.array(self._x, dtype=np.float64)

    @property
    def u_applied(self) -> tuple[float, float]:
        """The saturated command held over the previous step (0, 0 before the first advance) [N]."""
        return (self._uf, self._ur)

    def state_row(
        self, road_row: Sequence[float] | FloatArray, command_age: float = 0.0, passive_fallback: float = 0.0
    ) -> FloatArray:
        """The STATE row at t_k (field order of :data:`halfcar_ros.topics.STATE`).

        ``road_row`` is the ROAD row of step k; its road at t_k (``z_rf, z_rr, z_rf_dot, z_rr_dot``)
        enters the tyre forces and accelerations and is copied into the row.  ``u_f, u_r`` are the
        applied command of the previous step (see the module's timing convention);
        ``command_age`` [s] and ``passive_fallback`` (1.0 when the plant fell back to u = 0) are
        the node's and are copied.
        """
        r = road_row.tolist() if isinstance(road_row, np.ndarray) else [float(v) for v in road_row]
        return np.array(self.state_values(r, command_age, passive_fallback), dtype=np.float64)

    def state_values(
        self, road: Sequence[float], command_age: float = 0.0, passive_fallback: float = 0.0
    ) -> tuple[float, ...]:
        """:meth:`state_row` on plain Python floats (the offline loop's hot path): ``road`` is a ROAD row as a list."""
        return self._row(self._x, self._uf, self._ur, road, self._k, self.h, command_age, passive_fallback)

    def advance(self, u_cmd: Sequence[float] | FloatArray, road_row: Sequence[float] | FloatArray) -> None:
        """Integrate step k -> k+1 with ``u_cmd = (u_f, u_r)`` [N] saturated to ±u_max and held.

        ``road_row`` must be the ROAD row of step k (its ``k`` field is checked: ``ValueError``
        otherwise).  A NaN command raises ``ValueError`` and leaves the plant unchanged.
        """
        if isinstance(u_cmd, np.ndarray):
            uf, ur = u_cmd.tolist()
        else:
            uf, ur = float(u_cmd[0]), float(u_cmd[1])
        r = road_row.tolist() if isinstance(road_row, np.ndarray) else [float(v) for v in road_row]
        self.advance_values(uf, ur, r)

    def advance_values(self, uf: float, ur: float, r: Sequence[float]) -> None:
        """:meth:`advance` on plain Python floats: command ``uf, ur`` [N], ``r`` the ROAD row of step k as a list."""
        if len(r) != _ROAD_SIZE:
            raise ValueError(f"road row: expected {_ROAD_SIZE} values, got {len(r)}")
        if r[1] != self._k:
            raise ValueError(f"road row is for step {r[1]:g} but the plant is at step {self._k}")
        if uf != uf or ur != ur:
            raise ValueError(f"actuator command at step {self._k} is NaN: ({uf}, {ur})")
        lim = self._umax
        uf = lim if uf > lim else -lim if uf < -lim else uf
        ur = lim if ur > lim else -lim if ur < -lim else ur
        x = self._step(self._x, uf, ur, r)
        total = sum(x)  # one sum per step: far cheaper than max/min of the components
        if not -DIVERGENCE_BOUND < total < DIVERGENCE_BOUND:  # also false for NaN
            self._diverged(x)
        self._x = x
        self._uf = uf
        self._ur = ur
        self._k += 1
        if self._k == self.payload_step:
            self._take_payload()

    def _diverged(self, x: Sequence[float]) -> None:
        worst = max(range(len(x)), key=lambda i: abs(x[i]) if x[i] == x[i] else math.inf)
        raise PlantDivergedError(
            f"the plant diverged in step {self._k} -> {self._k + 1} (t = {(self._k + 1) * self.h:.6g} s): "
            f"{STATE_NAMES[worst]} = {x[worst]:.3g} (state sum beyond ±{DIVERGENCE_BOUND:g}); RK4 at "
            f"sim.rate_hz = {1.0 / self.h:g} is unstable for these vehicle parameters, or they make the model unstable"
        )
