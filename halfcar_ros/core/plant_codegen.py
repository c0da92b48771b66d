"""The plant's equations of motion as generated Python on plain floats: accelerations, state row, RK4 step.

One template (:func:`_accel_source`, MODEL.md section 3) is the single definition of the half-car's
accelerations; :func:`make_accelerations`, :func:`make_row_values` and :func:`make_stepper`
generate and compile functions from it with the vehicle's constants as literals, the spring and
damper specialised, and RK4's four stages inlined.  The plant step is on the lockstep graph's
critical path, hence straight-line code on floats, no numpy (``scripts/bench_plant.py`` prints
its cost).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, cast

from halfcar_ros.core.params import VehicleParams
from halfcar_ros.core.road_hermite import hermite_weights

# (z_c, vz, phi, vphi, z_f, vf, z_r, vr, u_f, u_r, z_rf, z_rr, v_rf, v_rr) -> (a_zc, a_phi, a_zf, a_zr)
AccelFn = Callable[
    [float, float, float, float, float, float, float, float, float, float, float, float, float, float],
    tuple[float, float, float, float],
]
State8 = tuple[float, float, float, float, float, float, float, float]
StepFn = Callable[[State8, float, float, Sequence[float]], State8]
RowFn = Callable[[State8, float, float, Sequence[float], int, float, float, float], tuple[float, ...]]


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

    This template is the single definition of the plant's accelerations: :func:`make_accelerations`,
    :func:`make_stepper` and :func:`make_row_values` generate their code from it, with the vehicle constants as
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
    exec(compile(source, f"<halfcar_ros.core.plant_codegen.{name}>", "exec"), namespace)
    return cast(Callable[..., Any], namespace[name])


def _indent(text: str, spaces: int) -> str:
    pad = " " * spaces
    return "".join(pad + line + "\n" for line in text.splitlines())


def make_accelerations(v: VehicleParams) -> AccelFn:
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


def make_row_values(v: VehicleParams) -> RowFn:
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


def make_stepper(v: VehicleParams, h: float, substeps: int) -> StepFn:
    """One plant step of length ``h``: ``substeps`` classical RK4 substeps, road by cubic Hermite.

    ``step(x, u_f, u_r, road)`` with ``road`` the 10 ROAD-row values (``t, k`` then the road at both
    ends of the step); the command must already be saturated.  The four stages are inlined
    (generated from :func:`_accel_source`); floats only.
    """
    rk4 = _rk4_source(v, h / substeps)
    if substeps == 1:
        return cast(StepFn, _compile(_one_step_source(rk4, h), "step"))
    # general substeps: Hermite weights at the stage times j/n and (j + 1/2)/n, evaluated per step
    n = substeps
    fractions = [(j / n, (j + 0.5) / n, (j + 1) / n) for j in range(n)]
    coeffs = [tuple(hermite_weights(s) for s in trio) for trio in fractions]
    return cast(StepFn, _compile(_substeps_source(rk4, h), "make")(coeffs))


def _rk4_source(v: VehicleParams, dt: float) -> str:
    """One classical RK4 substep of length ``dt`` as straight-line code on the state's floats.

    Stage s reads positions ``P{s}_*`` and velocities ``V{s}_*`` (stage 1 the state itself), writes
    accelerations ``A{s}_*``, and sees the road ``rf0...`` (stage 1), ``rfm...`` (stages 2, 3) or
    ``rf1...`` (stage 4); the update then advances the state in place.
    """
    half = repr(0.5 * dt)
    full = repr(dt)
    sixth = repr(dt / 6.0)
    stages = []
    pos = ("zc", "ph", "zf", "zr")
    vel = ("vz", "vp", "vf", "vr")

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
        names = dict(
            Z=P(s, "zc"), VZ=V(s, "vz"), P=P(s, "ph"), VP=V(s, "vp"), F=P(s, "zf"), VF=V(s, "vf"), R=P(s, "zr"),
            VR=V(s, "vr"), RF=f"rf{road}", RR=f"rr{road}", VRF=f"vrf{road}", VRR=f"vrr{road}",
            AZ=f"A{s}vz", AP=f"A{s}vp", AF=f"A{s}vf", AR=f"A{s}vr",
        )  # fmt: skip
        stages.append(_accel_source(v, **names))
    update = "\n".join(
        f"{p} += {sixth} * ({q} + 2.0 * (V2{q} + V3{q}) + V4{q})\n"
        f"{q} += {sixth} * (A1{q} + 2.0 * (A2{q} + A3{q}) + A4{q})"
        for p, q in zip(pos, vel, strict=True)
    )
    return "\n".join(stages) + "\n" + update


def _one_step_source(rk4: str, h: float) -> str:
    """``step`` with one substep: the road at mid-step in closed form from the row's two ends."""
    inv_h = repr(1.0 / h)
    eighth_h = repr(0.125 * h)
    return (
        "def step(x, uf, ur, r):\n"
        "    zc, vz, ph, vp, zf, vf, zr, vr = x\n"
        "    t_, k_, rf0, rr0, vrf0, vrr0, rf1, rr1, vrf1, vrr1 = r\n"
        f"    rfm = 0.5 * (rf0 + rf1) + {eighth_h} * (vrf0 - vrf1)\n"
        f"    rrm = 0.5 * (rr0 + rr1) + {eighth_h} * (vrr0 - vrr1)\n"
        f"    vrfm = 1.5 * (rf1 - rf0) * {inv_h} - 0.25 * (vrf0 + vrf1)\n"
        f"    vrrm = 1.5 * (rr1 - rr0) * {inv_h} - 0.25 * (vrr0 + vrr1)\n"
        + _indent(rk4, 4)
        + "    return (zc, vz, ph, vp, zf, vf, zr, vr)\n"
    )


def _substeps_source(rk4: str, h: float) -> str:
    """``make(COEFFS)`` returning ``step``: per substep, the road at its stage times from the Hermite weights."""
    inv_h = repr(1.0 / h)
    hh = repr(h)
    road_eval = []
    for tag, idx in (("0", 0), ("m", 1), ("1", 2)):
        road_eval.append(
            f"c = C[{idx}]\n"
            f"rf{tag} = c[0] * RF0 + c[1] * RF1 + {hh} * (c[2] * VF0 + c[3] * VF1)\n"
            f"rr{tag} = c[0] * RR0 + c[1] * RR1 + {hh} * (c[2] * VR0 + c[3] * VR1)\n"
            f"vrf{tag} = (c[4] * RF0 + c[5] * RF1) * {inv_h} + c[6] * VF0 + c[7] * VF1\n"
            f"vrr{tag} = (c[4] * RR0 + c[5] * RR1) * {inv_h} + c[6] * VR0 + c[7] * VR1"
        )
    return (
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
