"""The parameter schema: every parameter of the package once, with its default, unit, meaning and range.

Defaults are MODEL.md sections 4 and 10 (the seed scenario).  The offline core, the rclpy nodes
(a descriptor per spec) and the table of doc/parameters.md (:func:`markdown_table`) all read it.
"""

from __future__ import annotations

from typing import Any

from halfcar_ros.core.param_spec import ParamSpec

ROAD_TYPES: tuple[str, ...] = ("sine", "bump", "iso8608", "csv", "flat")
ISO_CLASSES: tuple[str, ...] = ("A", "B", "C", "D", "E", "F", "G", "H")
#: The built-in control laws: the seed paper's three, and skyhook (the classic baseline of suspension papers).
ALGORITHMS: tuple[str, ...] = ("passive", "conventional", "composite", "skyhook")
#: The laws the seed paper's claims are about (the demo's and a sweep's default set).
PAPER_ALGORITHMS: tuple[str, ...] = ("passive", "conventional", "composite")
#: The laws that estimate M and I.
ADAPTIVE_ALGORITHMS: tuple[str, ...] = ("conventional", "composite")
REGRESSIONS: tuple[str, ...] = ("increment", "filtered", "accelerometer")
MODES: tuple[str, ...] = ("lockstep", "realtime")
CSV_ABSCISSAE: tuple[str, ...] = ("time", "distance")


def _positive(name: str, default: float, unit: str, description: str, **kw: Any) -> ParamSpec:
    return ParamSpec(name, default, unit, description, low=0.0, low_open=True, **kw)


def _nonneg(name: str, default: float, unit: str, description: str, **kw: Any) -> ParamSpec:
    return ParamSpec(name, default, unit, description, low=0.0, **kw)


#: Every parameter, in the order of the table in doc/parameters.md.
SCHEMA: tuple[ParamSpec, ...] = (
    # vehicle (plant truth; the controller uses the springs, dampers and geometry as its known model)
    _positive("vehicle.M", 1100.0, "kg", "sprung (body) mass"),
    _positive("vehicle.I", 580.0, "kg m^2", "body pitch inertia about the centre of gravity"),
    _positive("vehicle.m_f", 80.0, "kg", "front unsprung (wheel) mass"),
    _positive("vehicle.m_r", 80.0, "kg", "rear unsprung (wheel) mass"),
    _positive("vehicle.k_f", 16000.0, "N/m", "front suspension spring stiffness (linear term)"),
    _positive("vehicle.k_r", 16000.0, "N/m", "rear suspension spring stiffness (linear term)"),
    _nonneg("vehicle.k_nf", 0.0, "N/m^3", "front spring cubic stiffness (F = k d + k_n d^3)"),
    _nonneg("vehicle.k_nr", 0.0, "N/m^3", "rear spring cubic stiffness"),
    _nonneg("vehicle.c_f", 1400.0, "N s/m", "front damper coefficient (in extension when asymmetric)"),
    _nonneg("vehicle.c_r", 1600.0, "N s/m", "rear damper coefficient (in extension when asymmetric)"),
    ParamSpec("vehicle.damper_asymmetric", False, "", "use c_*_comp in compression (d_dot <= 0)"),
    _nonneg("vehicle.c_f_comp", 1400.0, "N s/m", "front damper coefficient in compression (if asymmetric)"),
    _nonneg("vehicle.c_r_comp", 1600.0, "N s/m", "rear damper coefficient in compression (if asymmetric)"),
    _positive("vehicle.k_tf", 190000.0, "N/m", "front tyre stiffness"),
    _positive("vehicle.k_tr", 190000.0, "N/m", "rear tyre stiffness"),
    _nonneg("vehicle.c_tf", 1550.0, "N s/m", "front tyre damping"),
    _nonneg("vehicle.c_tr", 1650.0, "N s/m", "rear tyre damping"),
    _positive("vehicle.a", 1.6, "m", "distance from the centre of gravity to the front axle"),
    _positive("vehicle.b", 1.7, "m", "distance from the centre of gravity to the rear axle"),
    _positive("vehicle.g", 9.81, "m/s^2", "gravitational acceleration (static tyre loads)"),
    _positive("vehicle.travel_limit", 0.10, "m", "suspension travel limit, each side of static"),
    _positive("vehicle.u_max", 3000.0, "N", "actuator force limit per corner (plant and controller)"),
    # payload step (plant truth only: the controller is not told; MODEL.md section 3a)
    _nonneg(
        "vehicle.payload_t",
        2.5,
        "s",
        "time of the payload step: from the first step t_k >= payload_t on, the body's mass and inertia are "
        "M + payload_dM and I + payload_dI (positions and velocities continuous)",
        high=1.0e6,
    ),
    ParamSpec(
        "vehicle.payload_dM",
        0.0,
        "kg",
        "payload step of the body mass (negative: unloading; 0 with payload_dI = 0: no step)",
        low=-5000.0,
        high=5000.0,
    ),
    ParamSpec(
        "vehicle.payload_dI",
        0.0,
        "kg m^2",
        "payload step of the body pitch inertia (negative: unloading; 0 with payload_dM = 0: no step)",
        low=-5000.0,
        high=5000.0,
    ),
    # initial state (deviation from static equilibrium)
    ParamSpec("initial.z_c", 0.02, "m", "initial body heave", low=-0.5, high=0.5),
    ParamSpec("initial.z_c_dot", 0.0, "m/s", "initial body heave rate", low=-10.0, high=10.0),
    ParamSpec("initial.phi", 0.01, "rad", "initial pitch angle (front up positive)", low=-0.5, high=0.5),
    ParamSpec("initial.phi_dot", 0.0, "rad/s", "initial pitch rate", low=-10.0, high=10.0),
    ParamSpec("initial.z_f", 0.0, "m", "initial front wheel displacement", low=-0.5, high=0.5),
    ParamSpec("initial.z_f_dot", 0.0, "m/s", "initial front wheel velocity", low=-10.0, high=10.0),
    ParamSpec("initial.z_r", 0.0, "m", "initial rear wheel displacement", low=-0.5, high=0.5),
    ParamSpec("initial.z_r_dot", 0.0, "m/s", "initial rear wheel velocity", low=-10.0, high=10.0),
    # road
    ParamSpec("road.type", "sine", "", "road profile", choices=ROAD_TYPES),
    _positive("road.speed", 20.0, "m/s", "vehicle forward speed V (rear wheel delay (a+b)/V; ISO/CSV distance)"),
    ParamSpec(
        "road.rear_delay", True, "", "rear wheel meets the front wheel's road (a+b)/V later (else the same instant)"
    ),
    _nonneg("road.sine_amplitude", 0.03, "m", "seed sine amplitude"),
    _positive("road.sine_frequency", 5.0, "Hz", "seed sine frequency"),
    _nonneg("road.bump_height", 0.05, "m", "bump height A"),
    _positive("road.bump_length", 5.0, "m", "bump length L"),
    _nonneg("road.bump_start", 0.5, "s", "time t_0 at which the front wheel meets the bump"),
    ParamSpec("road.iso_class", "C", "", "ISO 8608 road class", choices=ISO_CLASSES),
    ParamSpec("road.iso_seed", 1, "", "random seed of the ISO 8608 phases (reproducible)", low=0, high=2**31 - 1),
    _positive("road.iso_n_min", 0.011, "cycles/m", "lowest spatial frequency of the ISO synthesis"),
    _positive("road.iso_n_max", 2.83, "cycles/m", "highest spatial frequency of the ISO synthesis"),
    ParamSpec("road.iso_n_count", 400, "", "number of sinusoids in the ISO synthesis", low=10, high=100000),
    _nonneg("road.iso_fade_length", 5.0, "m", "ISO road fades in over this distance so it starts level (0: off)"),
    ParamSpec(
        "road.csv_path",
        "",
        "",
        "CSV road file: two columns, abscissa and height [m]; relative to the params file; "
        "after its last point the height is held (a run longer than the file gets a warning)",
    ),
    ParamSpec("road.csv_abscissa", "time", "", "first CSV column: time [s] or distance [m]", choices=CSV_ABSCISSAE),
    # controller
    ParamSpec("controller.algorithm", "composite", "", "control law", choices=ALGORITHMS),
    _positive(
        "controller.k_1",
        10.0,
        "1/s",
        "heave position-error gain: alpha = z_d_dot - k_1 tanh(e_1) (m/s per unit tanh; 1/s for small e_1)",
        read_only=False,
    ),
    _positive(
        "controller.k_2",
        10.0,
        "m/s^2",
        "heave velocity-error gain: demanded acceleration -k_2 tanh(e_2) (1/s for small e_2)",
        read_only=False,
    ),
    _positive(
        "controller.k_3",
        10.0,
        "1/s",
        "pitch angle-error gain: alpha = phi_d_dot - k_3 tanh(e_3) (rad/s per unit tanh; 1/s for small e_3)",
        read_only=False,
    ),
    _positive(
        "controller.k_4",
        10.0,
        "rad/s^2",
        "pitch rate-error gain: demanded acceleration -k_4 tanh(e_4) (1/s for small e_4)",
        read_only=False,
    ),
    _nonneg(
        "controller.gamma_1",
        1.0e-5,
        "s^2/(kg^2 m^2)",
        "adaptation gain of theta_1 = 1/M (theta_1_hat_dot = gamma_1 (p_1 e_2 - kappa_1 W_1)); both adaptive laws",
        read_only=False,
    ),
    _nonneg(
        "controller.gamma_2",
        1.0e-5,
        "s^2/(kg^2 m^4)",
        "adaptation gain of theta_2 = 1/I (theta_2_hat_dot = gamma_2 (p_2 e_4 - kappa_2 W_2)); both adaptive laws",
        read_only=False,
    ),
    _nonneg(
        "controller.kappa_1",
        500.0,
        "",
        "composite weight of the prediction error W_1 = P_1 theta_1_hat - Q_1, heave (dimensionless; "
        "estimate converges at the rate gamma_1 kappa_1 P_1)",
        read_only=False,
    ),
    _nonneg(
        "controller.kappa_2",
        500.0,
        "",
        "composite weight of the prediction error W_2 = P_2 theta_2_hat - Q_2, pitch (dimensionless)",
        read_only=False,
    ),
    _nonneg(
        "controller.forgetting",
        0.1,
        "1/s",
        "forgetting rate l of the regression integrals P, Q (P_dot = -l P + p^2; 0 = the seed's pure integral)",
        read_only=False,
    ),
    ParamSpec(
        "controller.regression",
        "increment",
        "",
        "composite regression data: velocity increment vs trapezoid force (default), the same low-pass "
        "filtered, or the measured accelerations",
        choices=REGRESSIONS,
    ),
    _positive("controller.filter_tau", 0.02, "s", "time constant k_f of the filtered regression's first-order filters"),
    _positive("controller.M_min", 900.0, "kg", "lower bound of the mass the controller assumes"),
    _positive("controller.M_max", 1500.0, "kg", "upper bound of the mass the controller assumes"),
    _positive("controller.I_min", 400.0, "kg m^2", "lower bound of the inertia the controller assumes"),
    _positive("controller.I_max", 800.0, "kg m^2", "upper bound of the inertia the controller assumes"),
    _positive("controller.M_hat_0", 1000.0, "kg", "initial mass estimate"),
    _positive("controller.I_hat_0", 500.0, "kg m^2", "initial inertia estimate"),
    _positive(
        "controller.T_r",
        1.5,
        "s",
        "time after the first control step at which the quartic reference (heave and pitch) reaches rest",
        read_only=False,
    ),
    _nonneg(
        "controller.c_sky",
        3000.0,
        "N s/m",
        "skyhook: damping coefficient between each body corner and the sky, u = -c_sky (body velocity over the "
        "axle), per corner",
        read_only=False,
    ),
    # timing
    _positive("sim.rate_hz", 1000.0, "Hz", "plant and controller rate (fixed step h = 1/rate)", high=100000.0),
    ParamSpec("sim.substeps", 1, "", "RK4 substeps per plant step", low=1, high=1000),
    _positive("sim.duration", 5.0, "s", "run duration", high=1.0e6),
    ParamSpec("sim.mode", "lockstep", "", "timing mode", choices=MODES),
    ParamSpec(
        "sim.lockstep_timeout",
        5.0,
        "s",
        "lockstep: wall time to wait for a step's command or road sample (at least 10 ms: a step's round "
        "trip between processes takes ~0.3 ms, and one scheduling hiccup of a loaded machine several ms)",
        low=0.01,
    ),
    _positive(
        "sim.command_timeout", 0.005, "s", "realtime: command age after which the plant falls back to passive (u = 0)"
    ),
)

SPECS: dict[str, ParamSpec] = {spec.name: spec for spec in SCHEMA}
#: The parameters a realtime run may change while it runs (``ros2 param set /controller NAME VALUE``):
#: the controller's gains and its reference time.  Every other parameter is fixed for a run.
LIVE_PARAMETERS: tuple[str, ...] = tuple(spec.name for spec in SCHEMA if not spec.read_only)


def markdown_table() -> str:
    """The parameter table of doc/parameters.md: name, unit, default, allowed values, meaning."""
    rows = ["| parameter | unit | default | allowed | meaning |", "|---|---|---|---|---|"]
    for spec in SCHEMA:
        default = (
            f"'{spec.default}'"
            if isinstance(spec.default, str)
            else str(spec.default).lower()
            if isinstance(spec.default, bool)
            else f"{spec.default:g}"
            if isinstance(spec.default, float)
            else str(spec.default)
        )
        allowed = spec.allowed().replace(f" [{spec.unit}]", "") if spec.unit else spec.allowed()
        live = "; **live**: settable during a realtime run" if not spec.read_only else ""
        rows.append(f"| `{spec.name}` | {spec.unit} | {default} | {allowed} | {spec.description}{live} |")
    return "\n".join(rows)
