"""The half-car plant against independent references (MODEL.md sections 1-3).

References used here, none of them the plant's own code:

* ``ref_accelerations``: the equations of motion re-derived by virtual work (generalised forces
  ``Q = -sum_i J_i^T G_i``, with ``J_i`` the Jacobian of the travel ``d_i`` w.r.t.
  ``q = (z_c, phi, z_f, z_r)``), written with numpy, used by scipy's DOP853;
* ``ref_energy`` / ``ref_power``: MODEL.md section 3's energy and power flows, transcribed;
* ``linear_A``: the linearised model assembled by hand from mass, stiffness and damping matrices.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from halfcar_ros.core.params import Params, VehicleParams, defaults
from halfcar_ros.core.plant import HalfCarPlant, PlantRunner
from halfcar_ros.core.roads import make_road
from halfcar_ros.topics import ROAD, STATE

FloatArray = np.ndarray
RoadFn = Callable[[float], tuple[float, float, float, float]]


# ----------------------------------------------------------------------------------------------
# Independent references
# ----------------------------------------------------------------------------------------------
def ref_accelerations(v: VehicleParams, x: FloatArray, u: tuple[float, float], road4: FloatArray) -> FloatArray:
    """q_ddot by virtual work: M q'' = -J_f^T G_f - J_r^T G_r - e_3 F_tf - e_4 F_tr."""
    zc, vz, ph, vp, zf, vf, zr, vr = x
    q = np.array([zc, ph, zf, zr])
    qd = np.array([vz, vp, vf, vr])
    J_f = np.array([1.0, v.a * np.cos(ph), -1.0, 0.0])
    J_r = np.array([1.0, -v.b * np.cos(ph), 0.0, -1.0])
    d_f = q[0] + v.a * np.sin(q[1]) - q[2]
    d_r = q[0] - v.b * np.sin(q[1]) - q[3]
    dd_f, dd_r = J_f @ qd, J_r @ qd
    c_f = v.c_f_comp if (v.damper_asymmetric and dd_f <= 0.0) else v.c_f
    c_r = v.c_r_comp if (v.damper_asymmetric and dd_r <= 0.0) else v.c_r
    G_f = v.k_f * d_f + v.k_nf * d_f**3 + c_f * dd_f - u[0]
    G_r = v.k_r * d_r + v.k_nr * d_r**3 + c_r * dd_r - u[1]
    F_t = np.array([0.0, 0.0, v.k_tf * (zf - road4[0]) + v.c_tf * (vf - road4[2]),
                    v.k_tr * (zr - road4[1]) + v.c_tr * (vr - road4[3])])  # fmt: skip
    Q = -J_f * G_f - J_r * G_r - F_t
    return Q / np.array([v.M, v.I, v.m_f, v.m_r])


def ref_rhs(v: VehicleParams, u: tuple[float, float], road: RoadFn) -> Callable[[float, FloatArray], FloatArray]:
    def f(t: float, x: FloatArray) -> FloatArray:
        acc = ref_accelerations(v, x, u, np.array(road(t)))
        return np.array([x[1], acc[0], x[3], acc[1], x[5], acc[2], x[7], acc[3]])

    return f


def ref_energy(v: VehicleParams, x: FloatArray, road4: FloatArray) -> float:
    zc, vz, ph, vp, zf, vf, zr, vr = x
    d_f = zc + v.a * math.sin(ph) - zf
    d_r = zc - v.b * math.sin(ph) - zr
    kinetic = 0.5 * (v.M * vz**2 + v.I * vp**2 + v.m_f * vf**2 + v.m_r * vr**2)
    springs = 0.5 * v.k_f * d_f**2 + 0.25 * v.k_nf * d_f**4 + 0.5 * v.k_r * d_r**2 + 0.25 * v.k_nr * d_r**4
    tyres = 0.5 * v.k_tf * (zf - road4[0]) ** 2 + 0.5 * v.k_tr * (zr - road4[1]) ** 2
    return float(kinetic + springs + tyres)


def ref_power(v: VehicleParams, x: FloatArray, u: tuple[float, float], road4: FloatArray) -> tuple[float, ...]:
    """(P_act, P_damp, P_tyre_damp, P_road) [W], MODEL.md section 3."""
    _, vz, ph, vp, zf, vf, zr, vr = x
    dd_f = vz + v.a * math.cos(ph) * vp - vf
    dd_r = vz - v.b * math.cos(ph) * vp - vr
    c_f = v.c_f_comp if (v.damper_asymmetric and dd_f <= 0.0) else v.c_f
    c_r = v.c_r_comp if (v.damper_asymmetric and dd_r <= 0.0) else v.c_r
    F_tf = v.k_tf * (zf - road4[0]) + v.c_tf * (vf - road4[2])
    F_tr = v.k_tr * (zr - road4[1]) + v.c_tr * (vr - road4[3])
    return (
        u[0] * dd_f + u[1] * dd_r,
        c_f * dd_f**2 + c_r * dd_r**2,
        v.c_tf * (vf - road4[2]) ** 2 + v.c_tr * (vr - road4[3]) ** 2,
        -(F_tf * road4[2] + F_tr * road4[3]),
    )


def bump_road(A: float, L: float, V: float, t0: float, tau: float) -> RoadFn:
    """The bump of MODEL.md section 8 under both wheels (rear tau later), written out here."""
    w = 2.0 * math.pi * V / L

    def one(t: float) -> tuple[float, float]:
        s = t - t0
        if 0.0 <= s <= L / V:
            return 0.5 * A * (1.0 - math.cos(w * s)), 0.5 * A * w * math.sin(w * s)
        return 0.0, 0.0

    def road(t: float) -> tuple[float, float, float, float]:
        zf, vf = one(t)
        zr, vr = one(t - tau)
        return zf, zr, vf, vr

    return road


def linear_A(v: VehicleParams) -> FloatArray:
    """Linearised passive model (phi -> 0) in the plant's state order, from M, K, C by hand."""
    mass = np.diag([v.M, v.I, v.m_f, v.m_r])
    T_f = np.array([1.0, v.a, -1.0, 0.0])
    T_r = np.array([1.0, -v.b, 0.0, -1.0])
    e_3, e_4 = np.eye(4)[2], np.eye(4)[3]
    K = (
        v.k_f * np.outer(T_f, T_f)
        + v.k_r * np.outer(T_r, T_r)
        + v.k_tf * np.outer(e_3, e_3)
        + v.k_tr * np.outer(e_4, e_4)
    )
    C = (
        v.c_f * np.outer(T_f, T_f)
        + v.c_r * np.outer(T_r, T_r)
        + v.c_tf * np.outer(e_3, e_3)
        + v.c_tr * np.outer(e_4, e_4)
    )
    A_q = np.zeros((8, 8))  # order (q, q_dot)
    A_q[:4, 4:] = np.eye(4)
    A_q[4:, :4] = -np.linalg.solve(mass, K)
    A_q[4:, 4:] = -np.linalg.solve(mass, C)
    perm = [0, 4, 1, 5, 2, 6, 3, 7]  # plant index i <- (q, q_dot) index perm[i]
    return A_q[np.ix_(perm, perm)]


def bump_params(**extra: object) -> Params:
    values: dict[str, object] = {"road.type": "bump", "sim.duration": 3.0}
    values.update(extra)
    return defaults().with_values(**values)  # type: ignore[arg-type]


def run_plant(p: Params, u: tuple[float, float], n: int | None = None) -> FloatArray:
    """States x(t_k), k = 0..N, of the PlantRunner on make_road(p) with a constant command."""
    road = make_road(p)
    run = PlantRunner(p)
    N = p.sim.steps if n is None else n
    rows = road.rows(N, p.sim.dt)
    xs = np.empty((N + 1, 8))
    xs[0] = run.x
    cmd = np.array(u)
    for k in range(N):
        run.advance(cmd, rows[k])
        xs[k + 1] = run.x
    return xs


def reference_solution(p: Params, u: tuple[float, float], t_eval: FloatArray) -> FloatArray:
    """DOP853 (rtol 1e-11) on the exact bump road, restarted at each kink of the road's curvature."""
    r = p.road
    tau = (p.vehicle.a + p.vehicle.b) / r.speed if r.rear_delay else 0.0
    road = bump_road(r.bump_height, r.bump_length, r.speed, r.bump_start, tau)
    f = ref_rhs(p.vehicle, u, road)
    dur = r.bump_length / r.speed
    T = float(t_eval[-1])
    breaks = sorted({0.0, T, *(b for b in (r.bump_start, r.bump_start + dur, r.bump_start + tau,
                                            r.bump_start + dur + tau) if 0.0 < b < T)})  # fmt: skip
    x = np.array(p.initial.as_tuple())
    out = np.empty((t_eval.size, 8))
    out[0] = x
    for t_a, t_b in itertools.pairwise(breaks):
        sel = (t_eval > t_a + 1e-12) & (t_eval <= t_b + 1e-12)
        sol = solve_ivp(
            f, (t_a, t_b), x, method="DOP853", rtol=1e-11, atol=1e-14, t_eval=t_eval[sel], dense_output=True
        )
        assert sol.success
        out[sel] = sol.y.T
        x = sol.sol(t_b)
    return out


# ----------------------------------------------------------------------------------------------
# Pointwise physics
# ----------------------------------------------------------------------------------------------
NONLINEAR = {
    "vehicle.k_nf": 2.0e6,
    "vehicle.k_nr": 3.0e6,
    "vehicle.damper_asymmetric": True,
    "vehicle.c_f_comp": 700.0,
    "vehicle.c_r_comp": 900.0,
}


@pytest.mark.parametrize("nonlinear", [False, True])
def test_derivatives_match_virtual_work_reference(nonlinear: bool) -> None:
    v = (defaults().with_values(**NONLINEAR) if nonlinear else defaults()).vehicle  # type: ignore[arg-type]
    plant = HalfCarPlant(v)
    rng = np.random.default_rng(3)
    for _ in range(200):
        x = rng.normal(0.0, [0.05, 0.5, 0.2, 1.0, 0.02, 0.5, 0.02, 0.5])
        road4 = rng.normal(0.0, [0.02, 0.02, 0.3, 0.3])
        u = (float(rng.uniform(-2500, 2500)), float(rng.uniform(-2500, 2500)))
        xd = plant.derivatives(x, u[0], u[1], road4)
        acc = ref_accelerations(v, x, u, road4)
        np.testing.assert_allclose(xd[[0, 2, 4, 6]], x[[1, 3, 5, 7]], rtol=0, atol=0)
        np.testing.assert_allclose(xd[[1, 3, 5, 7]], acc, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("nonlinear", [False, True])
def test_energy_rate_equals_power_terms_pointwise(nonlinear: bool) -> None:
    """dE/dt along the dynamics (central difference of the reference energy) = P_act - P_damp - P_tyre + P_road."""
    v = (defaults().with_values(**NONLINEAR) if nonlinear else defaults()).vehicle  # type: ignore[arg-type]
    plant = HalfCarPlant(v)
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = rng.normal(0.0, [0.05, 0.5, 0.3, 1.0, 0.02, 0.5, 0.02, 0.5])
        road4 = rng.normal(0.0, [0.02, 0.02, 0.3, 0.3])
        u = (float(rng.uniform(-2500, 2500)), float(rng.uniform(-2500, 2500)))
        xd = plant.derivatives(x, u[0], u[1], road4)
        eps = 1e-6
        r_dot = np.array([road4[2], road4[3], 0.0, 0.0])  # road accelerations do not enter E
        e_plus = ref_energy(v, x + eps * xd, road4 + eps * r_dot)
        e_minus = ref_energy(v, x - eps * xd, road4 - eps * r_dot)
        de_dt = (e_plus - e_minus) / (2 * eps)
        p = ref_power(v, x, u, road4)
        rhs = p[0] - p[1] - p[2] + p[3]
        assert de_dt == pytest.approx(rhs, rel=1e-6, abs=1e-6 * sum(abs(q) for q in p))
        # the plant's own energy and power methods agree with the transcription of MODEL.md
        assert plant.energy(x, road4) == pytest.approx(ref_energy(v, x, road4), rel=1e-13)
        terms = plant.power_terms(x, u[0], u[1], road4)
        np.testing.assert_allclose(
            [terms.p_act, terms.p_damp, terms.p_tyre_damp, terms.p_road], p, rtol=1e-12, atol=1e-9
        )
        assert terms.dE_dt == pytest.approx(rhs, rel=1e-12, abs=1e-9)


# ----------------------------------------------------------------------------------------------
# Energy balance over a run (MODEL.md section 3)
# ----------------------------------------------------------------------------------------------
def energy_closure(p: Params, u: tuple[float, float], h: float, T: float) -> tuple[float, float]:
    """(|E(T) - E(0) - W(T)|, gross throughput G(T)) with W, G integrated as augmented states.

    The plant's derivatives and the reference power are integrated together by the same
    classical RK4 (stage times t, t+h/2, t+h, exact road), so the work integral W uses exactly the
    RK4 stages of the state: the closure error is the RK4 error of the exact invariant E - W.
    """
    v = p.vehicle
    plant = HalfCarPlant(v)
    r = p.road
    tau = (v.a + v.b) / r.speed if r.rear_delay else 0.0
    road = bump_road(r.bump_height, r.bump_length, r.speed, r.bump_start, tau)

    def f(t: float, y: FloatArray) -> FloatArray:
        road4 = np.array(road(t))
        x = y[:8]
        pw = ref_power(v, x, u, road4)
        return np.concatenate(
            [
                plant.derivatives(x, u[0], u[1], road4),
                [pw[0] - pw[1] - pw[2] + pw[3], abs(pw[0]) + pw[1] + pw[2] + abs(pw[3])],
            ]
        )

    n = round(T / h)
    y = np.concatenate([np.array(p.initial.as_tuple()), [0.0, 0.0]])
    for k in range(n):
        t = k * h
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    e0 = ref_energy(v, np.array(p.initial.as_tuple()), np.array(road(0.0)))
    e1 = ref_energy(v, y[:8], np.array(road(n * h)))
    return abs(e1 - e0 - y[8]), float(y[9])


@pytest.mark.parametrize("nonlinear", [False, True])
def test_energy_balance_bump_road_constant_forces(nonlinear: bool) -> None:
    """3 s of the bump road (both wheels, rear delayed: breakpoints on the grid, so the road is
    smooth inside every step), u = (300, -200) N: closure < 1e-7 of the throughput at 1 kHz, and
    >= 10x smaller at 2 kHz (RK4: ~16x).  The nonlinear case adds the cubic springs and a large
    pitch (phi(0) = 0.05 rad, travel ~8 cm), where only the cos(phi) moment arms balance the sin(phi) travel."""
    extra: dict[str, object] = {"vehicle.k_nf": 2.0e6, "vehicle.k_nr": 3.0e6, "initial.phi": 0.05} if nonlinear else {}
    p = bump_params(**extra)
    u = (300.0, -200.0)
    err_1, gross_1 = energy_closure(p, u, 1e-3, 3.0)
    err_2, gross_2 = energy_closure(p, u, 5e-4, 3.0)
    rel_1, rel_2 = err_1 / gross_1, err_2 / gross_2
    print(f"energy closure ({'nonlinear' if nonlinear else 'linear'}): 1 kHz {rel_1:.3e}, 2 kHz {rel_2:.3e}, "
          f"ratio {rel_1 / rel_2:.1f}, throughput {gross_1:.1f} J")  # fmt: skip
    assert rel_1 < 1e-7
    assert rel_1 / rel_2 >= 10.0


def test_plant_runner_is_the_rk4_of_the_derivatives() -> None:
    """The runner's trajectory (Hermite road, inlined RK4) equals a plain RK4 of HalfCarPlant.derivatives
    on the exact road to round-off plus the Hermite error (~1e-11 m on this bump)."""
    p = bump_params(**{"sim.duration": 1.0}, **NONLINEAR, **{"initial.phi": 0.1})
    u = (300.0, -200.0)
    xs = run_plant(p, u)
    plant = HalfCarPlant(p.vehicle)
    road = make_road(p)
    h = p.sim.dt
    x = np.array(p.initial.as_tuple())
    worst = 0.0
    for k in range(p.sim.steps):
        t = k * h
        k1 = plant.derivatives(x, *u, road.sample(t))
        k2 = plant.derivatives(x + h / 2 * k1, *u, road.sample(t + h / 2))
        k3 = plant.derivatives(x + h / 2 * k2, *u, road.sample(t + h / 2))
        k4 = plant.derivatives(x + h * k3, *u, road.sample(t + h, left=True))
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        worst = max(worst, float(np.max(np.abs(x[[0, 2, 4, 6]] - xs[k + 1, [0, 2, 4, 6]]))))
    assert worst < 1e-10


# ----------------------------------------------------------------------------------------------
# Against scipy's DOP853
# ----------------------------------------------------------------------------------------------
def test_passive_plant_matches_dop853_on_bump() -> None:
    p = bump_params()
    xs = run_plant(p, (0.0, 0.0))
    t = np.arange(xs.shape[0]) * p.sim.dt
    ref = reference_solution(p, (0.0, 0.0), t)
    dev = np.max(np.abs(xs[:, [0, 2, 4, 6]] - ref[:, [0, 2, 4, 6]]), axis=0)
    print("max |plant - DOP853| (z_c, phi, z_f, z_r):", dev)
    assert np.all(dev < 1e-8)
    assert np.max(np.abs(ref[:, 4])) > 0.01  # the bump really moved the wheels


def test_nonlinear_plant_matches_dop853() -> None:
    """Cubic springs, asymmetric dampers, phi(0) = 0.15 rad and constant actuator forces, 3 s of bump.

    Tolerance 2e-7 m (measured: ~9e-8 at 1 kHz, ~5e-8 with 2 substeps).  The asymmetric damper's
    force has a kink (its slope d F/d d_dot jumps from c_comp to c_ext) wherever a travel rate
    crosses zero, at times that are not grid points; a step straddling such a kink is only second
    order, so the error falls about 3x, not 16x, when the step halves (the cubic spring alone
    keeps the fourth order: 4.5e-8 -> 2.8e-9 m).  The bound is twice the measured 1 kHz deviation,
    and the substepped run must be closer to the reference.
    """
    p = bump_params(**NONLINEAR, **{"initial.phi": 0.15})
    u = (300.0, -200.0)
    xs = run_plant(p, u)
    xs2 = run_plant(p.with_values(**{"sim.substeps": 2}), u)
    t = np.arange(xs.shape[0]) * p.sim.dt
    ref = reference_solution(p, u, t)
    dev = np.max(np.abs(xs[:, [0, 2, 4, 6]] - ref[:, [0, 2, 4, 6]]), axis=0)
    dev2 = np.max(np.abs(xs2[:, [0, 2, 4, 6]] - ref[:, [0, 2, 4, 6]]), axis=0)
    print("nonlinear: max |plant - DOP853| (z_c, phi, z_f, z_r):", dev, "2 substeps:", dev2)
    assert np.all(dev < 2e-7)
    assert np.max(dev2) < np.max(dev)


# ----------------------------------------------------------------------------------------------
# Natural frequencies
# ----------------------------------------------------------------------------------------------
def test_jacobian_of_derivatives_is_the_hand_built_linear_model() -> None:
    v = defaults().vehicle
    plant = HalfCarPlant(v)
    eps = 1e-7
    J = np.empty((8, 8))
    for j in range(8):
        dx = np.zeros(8)
        dx[j] = eps
        J[:, j] = (plant.derivatives(dx, 0.0, 0.0, np.zeros(4)) - plant.derivatives(-dx, 0.0, 0.0, np.zeros(4))) / (
            2 * eps
        )
    np.testing.assert_allclose(J, linear_A(v), rtol=1e-6, atol=1e-6)


def _free_response(p: Params, x0: FloatArray, coord: int) -> FloatArray:
    p = p.with_values(**{f"initial.{name}": float(val) for name, val in zip(
        ("z_c", "z_c_dot", "phi", "phi_dot", "z_f", "z_f_dot", "z_r", "z_r_dot"), x0, strict=True)})  # fmt: skip
    run = PlantRunner(p)
    n = p.sim.steps
    rows = np.zeros((n, ROAD.size))
    rows[:, 1] = np.arange(n)
    out = np.empty(n + 1)
    out[0] = run.x[coord]
    zero = np.zeros(2)
    for k in range(n):
        run.advance(zero, rows[k])
        out[k + 1] = run.x[coord]
    return out


def _spectral_peak(sig: FloatArray, dt: float, nfft: int = 1 << 21) -> float:
    """Frequency [Hz] of the largest |FFT| bin (zero-padded), refined by a parabola through log|X|."""
    mag = np.abs(np.fft.rfft(sig, nfft))
    i = int(np.argmax(mag[1:])) + 1
    y0, y1, y2 = np.log(mag[i - 1 : i + 2])
    delta = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    return float((i + delta) / (nfft * dt))


def _modes(v: VehicleParams) -> list[tuple[complex, FloatArray]]:
    lam, vec = np.linalg.eig(linear_A(v))
    return [(complex(lam[j]), vec[:, j]) for j in np.argsort(lam.imag) if lam[j].imag > 0]


@pytest.mark.parametrize(
    ("damping", "duration"),
    [(0.02, 60.0), (1.0, 20.0)],
    ids=["light-damping", "seed-damping"],
)
def test_natural_frequencies_eigen_vs_spectral_peaks(damping: float, duration: float) -> None:
    """Each mode of the linearised model excited alone (x(0) = Re of its eigenvector, 1 mm scale);
    the FFT peak of the free response of its dominant coordinate vs the eigenvalue.

    Light damping (every damper x 0.02, so the peaks are sharp): the peak must sit at the damped
    natural frequency Im(lambda)/2pi within 2 %.  Seed damping (zeta up to 0.5 in pitch): the
    spectrum of a decaying mode peaks away from Im(lambda), so the eigenvalue's prediction is the
    peak of that mode's spectrum |c v_i/(i w - lambda) + conj(c v_i)/(i w - conj(lambda))|, computed
    from lambda and v alone; the simulated peak must agree within 2 %.
    """
    base = defaults()
    p = base.with_values(**{
        "vehicle.c_f": base.vehicle.c_f * damping, "vehicle.c_r": base.vehicle.c_r * damping,
        "vehicle.c_tf": base.vehicle.c_tf * damping, "vehicle.c_tr": base.vehicle.c_tr * damping,
        "road.type": "flat", "sim.duration": duration,
    })  # fmt: skip
    found = []
    for lam, vec in _modes(p.vehicle):
        coord = int(np.argmax(np.abs(vec[[0, 2, 4, 6]]))) * 2
        c = 1e-3 / vec[coord]
        x0 = np.real(c * vec)
        peak = _spectral_peak(_free_response(p, x0, coord), p.sim.dt)
        if damping < 0.1:
            expected = lam.imag / (2 * math.pi)
        else:
            w = np.linspace(0.01, 4 * abs(lam), 400001)
            spec = np.abs(c * vec[coord] / (1j * w - lam) + np.conj(c * vec[coord]) / (1j * w - np.conj(lam)))
            expected = float(w[np.argmax(spec)] / (2 * math.pi))
        found.append((lam.imag / (2 * math.pi), expected, peak))
        assert peak == pytest.approx(expected, rel=0.02)
    print(f"damping x{damping}: (Im(lambda)/2pi, expected peak, simulated peak) Hz:",
          [tuple(round(f, 4) for f in row) for row in found])  # fmt: skip
    # two body modes near 1-2 Hz, two wheel-hop modes near 7-8 Hz
    freqs = sorted(row[0] for row in found)
    assert 0.5 < freqs[0] < freqs[1] < 2.5 < 6.0 < freqs[2] < freqs[3] < 10.0


# ----------------------------------------------------------------------------------------------
# Runner conventions
# ----------------------------------------------------------------------------------------------
def test_saturation_clips_and_reports_applied_command() -> None:
    p = bump_params(**{"sim.duration": 0.2})
    road = make_road(p)
    rows = road.rows(p.sim.steps, p.sim.dt)
    clipped = PlantRunner(p)
    exact = PlantRunner(p)
    umax = p.vehicle.u_max
    for k in range(p.sim.steps):
        clipped.advance(np.array([5000.0, -1e9]), rows[k])
        exact.advance(np.array([umax, -umax]), rows[k])
    row = clipped.state_row(road.row(p.sim.steps, p.sim.dt))
    assert row[STATE.index("u_f")] == umax
    assert row[STATE.index("u_r")] == -umax
    np.testing.assert_array_equal(clipped.x, exact.x)
    with pytest.raises(ValueError, match="NaN"):
        clipped.advance(np.array([math.nan, 0.0]), road.row(p.sim.steps, p.sim.dt))
    assert HalfCarPlant(p.vehicle).saturate(-4000.0) == -umax


def test_state_row_fields_and_timing_convention() -> None:
    p = bump_params(**NONLINEAR)
    road = make_road(p)
    run = PlantRunner(p)
    plant = HalfCarPlant(p.vehicle)
    dt = p.sim.dt
    r0 = road.row(0, dt)
    row0 = run.state_row(r0, command_age=0.002, passive_fallback=1.0)
    assert row0.shape == (STATE.size,)
    f = STATE.as_dict(row0)
    assert (f["t"], f["k"], f["u_f"], f["u_r"]) == (0.0, 0.0, 0.0, 0.0)
    assert (f["command_age"], f["passive_fallback"]) == (0.002, 1.0)
    u = (1234.0, -567.0)
    k_target = 600  # on the bump
    for k in range(k_target):
        run.advance(np.array(u), road.row(k, dt))
    assert run.k == k_target and run.t == pytest.approx(k_target * dt)
    rk = road.row(k_target, dt)
    f = STATE.as_dict(run.state_row(rk))
    x = run.x
    v = p.vehicle
    road4 = road.sample(k_target * dt)
    np.testing.assert_array_equal(
        [f[n] for n in ("z_c", "z_c_dot", "phi", "phi_dot", "z_f", "z_f_dot", "z_r", "z_r_dot")], x
    )
    assert (f["t"], f["k"], f["u_f"], f["u_r"]) == (pytest.approx(0.6), 600.0, u[0], u[1])
    np.testing.assert_allclose([f["z_rf"], f["z_rr"], f["z_rf_dot"], f["z_rr_dot"]], road4, rtol=1e-14, atol=1e-16)
    assert f["d_f"] == pytest.approx(x[0] + v.a * math.sin(x[2]) - x[4], abs=1e-15)
    assert f["d_r"] == pytest.approx(x[0] - v.b * math.sin(x[2]) - x[6], abs=1e-15)
    assert f["d_f_dot"] == pytest.approx(x[1] + v.a * math.cos(x[2]) * x[3] - x[5], abs=1e-14)
    assert f["d_r_dot"] == pytest.approx(x[1] - v.b * math.cos(x[2]) * x[3] - x[7], abs=1e-14)
    acc = ref_accelerations(v, x, u, road4)  # command held over the previous step
    assert f["z_c_ddot"] == pytest.approx(acc[0], rel=1e-12)
    assert f["phi_ddot"] == pytest.approx(acc[1], rel=1e-12)
    assert f["F_tf"] == pytest.approx(v.k_tf * (x[4] - road4[0]) + v.c_tf * (x[5] - road4[2]), rel=1e-12)
    assert f["F_tr"] == pytest.approx(v.k_tr * (x[6] - road4[1]) + v.c_tr * (x[7] - road4[3]), rel=1e-12)
    assert plant.tyre_forces(x, road4) == pytest.approx((f["F_tf"], f["F_tr"]), rel=1e-12)
    with pytest.raises(ValueError, match="step"):
        run.advance(np.zeros(2), road.row(k_target + 1, dt))


def test_substeps_converge_to_the_same_trajectory() -> None:
    """sim.substeps = 4 integrates the same Hermite road 4x finer: 1 kHz vs 4 substeps differ by
    RK4's error only (< 1e-8 m on the bump), and the substepped run is closer to DOP853."""
    p1 = bump_params(**{"sim.duration": 1.5})
    p4 = p1.with_values(**{"sim.substeps": 4})
    x1 = run_plant(p1, (300.0, -200.0))
    x4 = run_plant(p4, (300.0, -200.0))
    ref = reference_solution(p1, (300.0, -200.0), np.arange(x1.shape[0]) * p1.sim.dt)
    d1 = np.max(np.abs(x1[:, [0, 2, 4, 6]] - ref[:, [0, 2, 4, 6]]))
    d4 = np.max(np.abs(x4[:, [0, 2, 4, 6]] - ref[:, [0, 2, 4, 6]]))
    assert d4 < d1 < 1e-8


def test_a_diverging_plant_stops_with_an_error_naming_the_step_and_the_state() -> None:
    """A 10 g wheel on a 190 kN/m tyre: the wheel hop (~4400 rad/s) is beyond RK4's stability limit
    at 1 ms (|h w| < 2.8); the first step blows up, and the plant says so instead of publishing it."""
    from halfcar_ros.core.plant import PlantDivergedError, PlantRunner
    from halfcar_ros.core.simulation import simulate

    p = defaults().with_values(**{"vehicle.m_f": 0.01, "sim.duration": 1.0})
    runner = PlantRunner(p)
    before = runner.state_values(make_road(p).rows(2, p.sim.dt).tolist()[0])
    with pytest.raises(PlantDivergedError, match=r"diverged in step 0 -> 1 \(t = 0.001 s\): z_f_dot = "):
        runner.advance_values(0.0, 0.0, make_road(p).rows(2, p.sim.dt).tolist()[0])
    assert runner.k == 0 and runner.state_values(make_road(p).rows(2, p.sim.dt).tolist()[0]) == before  # undone
    # a 1 kg wheel: overdamped wheel-hop pole at about -2900 1/s, just beyond RK4's real-axis limit
    # (h lambda > -2.785) at 1 ms: diverges after tens of steps; at 0.1 ms (-0.29) it does not
    wheel = p.with_values(**{"vehicle.m_f": 1.0})
    with pytest.raises(PlantDivergedError, match="z_f_dot"):
        simulate(wheel)
    states = simulate(wheel.with_values(**{"sim.rate_hz": 10000.0})).topics["/halfcar/state"]
    assert np.abs(states[:, 2:10]).max() < 10.0


def test_a_road_hundreds_of_metres_high_is_not_divergence(tmp_path) -> None:
    """The displacements are absolute and follow the road: a smooth climb of 500 m in 30 s (a CSV
    road) runs to the end, the body riding 500 m up."""
    from halfcar_ros.core.simulation import simulate

    t = np.linspace(0.0, 30.0, 301)
    height = 250.0 * (1.0 - np.cos(np.pi * t / 30.0))
    csv = tmp_path / "hill.csv"
    csv.write_text("time,height\n" + "".join(f"{a:.6f},{b:.9f}\n" for a, b in zip(t, height, strict=True)))
    p = defaults().with_values(
        **{"road.type": "csv", "road.csv_path": str(csv), "sim.duration": 30.0, "controller.algorithm": "passive"}
    )
    states = simulate(p).topics["/halfcar/state"]
    assert abs(states[-1, 2] - 500.0) < 1.0  # z_c at the top of the hill
