"""Parameters: one schema for the whole package, typed dataclasses, and validation.

Every parameter is defined once, in :data:`SCHEMA`, with its default, unit, description and the
values it allows.  The same schema is used by

* the offline core (:func:`load_params` reads a ROS 2 params file),
* the rclpy nodes (they declare each parameter with a descriptor built from its spec),
* the parameter table of doc/parameters.md (``python -m halfcar_ros.core.params --markdown``).

Parameter names are dotted ROS 2 names (``vehicle.M``); in a params file they are written nested::

    /**:
      ros__parameters:
        vehicle:
          M: 1100.0

Types follow ROS 2 strictly: rclpy does not coerce ``3`` to ``3.0`` for a double parameter, so
neither does this loader (the error says how to write it).  A bad value raises
:class:`ParamError`, whose text is one line naming the file, the parameter, the value and what is
allowed; the command-line entry points turn it into exit code 2.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Union

import numpy as np
import numpy.typing as npt
import yaml

ParamValue = Union[bool, int, float, str]  # noqa: UP007 - runtime alias, Python 3.10
FloatLike = Union[float, npt.NDArray[np.float64]]  # noqa: UP007 - runtime alias, Python 3.10

#: Node names that may have their own section in a params file (besides ``/**``).
NODE_NAMES: tuple[str, ...] = (
    "road_profile",
    "plant_simulator",
    "controller",
    "power_monitor",
    "recorder",
    "bag_player",
    "simulate",
)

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


class ParamError(ValueError):
    """A parameter (or parameter file) is invalid.  ``str()`` is a single line for the user."""

    def __init__(self, source: str, param: str, message: str) -> None:
        self.source = source
        self.param = param
        self.message = message
        super().__init__(f"{source}: parameter '{param}': {message}" if param else f"{source}: {message}")


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: dotted name, default (whose Python type is the ROS type), unit, meaning, allowed values.

    ``low``/``high`` bound numeric values (``low_open``/``high_open`` make a bound exclusive);
    ``choices`` lists the allowed strings; ``read_only`` parameters cannot change during a run (the
    others are the controller's gains, settable on the controller node during a realtime run:
    :data:`LIVE_PARAMETERS`).
    """

    name: str
    default: ParamValue
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    read_only: bool = True

    @property
    def kind(self) -> type:
        return type(self.default)

    def allowed(self) -> str:
        """Human-readable statement of what the parameter allows."""
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        kind = {bool: "a boolean", int: "an integer", float: "a floating-point number", str: "a string"}[self.kind]
        parts = [kind]
        if self.low is not None and self.high is not None:
            lo = "(" if self.low_open else "["
            hi = ")" if self.high_open else "]"
            parts.append(f"in {lo}{_fmt(self.low)}, {_fmt(self.high)}{hi}")
        elif self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {_fmt(self.low)}")
        elif self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {_fmt(self.high)}")
        if self.unit:
            parts.append(f"[{self.unit}]")
        return " ".join(parts)

    def check(self, value: object, source: str) -> ParamValue:
        """Return ``value`` if it is of the right type and in range, else raise :class:`ParamError`."""
        kind = self.kind
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamError(source, self.name, f"got {value!r}; allowed: {self.allowed()}")
            if isinstance(value, int):
                raise ParamError(
                    source,
                    self.name,
                    f"got the integer {value}; ROS 2 does not convert integers to doubles, write {value}.0 "
                    f"(allowed: {self.allowed()})",
                )
            if not math.isfinite(value):
                raise ParamError(source, self.name, f"got {value}; allowed: a finite number, {self.allowed()}")
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParamError(source, self.name, f"got {value!r}; allowed: {self.allowed()}")
        elif kind is bool:
            if not isinstance(value, bool):
                raise ParamError(source, self.name, f"got {value!r}; allowed: true or false")
        elif kind is str:
            if not isinstance(value, str):
                raise ParamError(source, self.name, f"got {value!r}; allowed: {self.allowed()}")
            if self.choices is not None and value not in self.choices:
                hint = closest_name(value, self.choices)
                raise ParamError(
                    source,
                    self.name,
                    f"got '{value}'; allowed: {self.allowed()}" + (f" (did you mean '{hint}'?)" if hint else ""),
                )
        if kind in (int, float):
            number = float(value)  # type: ignore[arg-type]
            too_low = self.low is not None and (number <= self.low if self.low_open else number < self.low)
            too_high = self.high is not None and (number >= self.high if self.high_open else number > self.high)
            if too_low or too_high:
                raise ParamError(source, self.name, f"got {value}; allowed: {self.allowed()}")
        return value  # type: ignore[return-value]


def _fmt(x: float) -> str:
    return f"{x:g}"


def closest_name(name: str, candidates: tuple[str, ...] | list[str]) -> str | None:
    """The candidate ``name`` was probably meant to be: the only one of its section whose last part
    starts ``name``'s (``vehicle.Mass`` -> ``vehicle.M``) or is started by it, else the same ignoring
    case for last parts of two letters or more, else the closest spelling in its section, else
    anywhere (``vehicle.mf`` -> ``vehicle.m_f``)."""
    pool = list(candidates)
    section, _, leaf = name.rpartition(".")
    same = [c for c in pool if c.rpartition(".")[0] == section]
    if leaf:
        for fold in (str, str.lower):
            typed = fold(leaf)
            prefixed = []
            for c in same:
                last = fold(c.rpartition(".")[2])
                if fold is str.lower and (len(last) < 2 or len(typed) < 2):
                    continue
                if last and (typed.startswith(last) or last.startswith(typed)):
                    prefixed.append(c)
            if len(prefixed) == 1:
                return prefixed[0]
    for group in (same, pool):
        match = difflib.get_close_matches(name, group, n=1, cutoff=0.5)
        if match:
            return match[0]
    return None


def _positive(name: str, default: float, unit: str, description: str, **kw: Any) -> ParamSpec:
    return ParamSpec(name, default, unit, description, low=0.0, low_open=True, **kw)


def _nonneg(name: str, default: float, unit: str, description: str, **kw: Any) -> ParamSpec:
    return ParamSpec(name, default, unit, description, low=0.0, **kw)


# --------------------------------------------------------------------------------------------
# The schema.  Defaults are MODEL.md section 4 and 10 (the seed scenario).
# --------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------
# Typed views
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class VehicleParams:
    """Plant truth (MODEL.md section 4).  SI units."""

    M: float
    I: float
    m_f: float
    m_r: float
    k_f: float
    k_r: float
    k_nf: float
    k_nr: float
    c_f: float
    c_r: float
    damper_asymmetric: bool
    c_f_comp: float
    c_r_comp: float
    k_tf: float
    k_tr: float
    c_tf: float
    c_tr: float
    a: float
    b: float
    g: float
    travel_limit: float
    u_max: float
    payload_t: float = 2.5
    payload_dM: float = 0.0
    payload_dI: float = 0.0

    @property
    def static_tyre_load_front(self) -> float:
        """F_f0 = (M b/(a+b) + m_f) g  [N] (before any payload step)."""
        return (self.M * self.b / (self.a + self.b) + self.m_f) * self.g

    @property
    def static_tyre_load_rear(self) -> float:
        """F_r0 = (M a/(a+b) + m_r) g  [N] (before any payload step)."""
        return (self.M * self.a / (self.a + self.b) + self.m_r) * self.g

    @property
    def has_payload_step(self) -> bool:
        """Whether the body's mass or inertia jumps at ``payload_t`` (MODEL.md section 3a)."""
        return self.payload_dM != 0.0 or self.payload_dI != 0.0

    def loaded(self) -> VehicleParams:
        """The vehicle after the payload step: ``M + payload_dM``, ``I + payload_dI``, no further step."""
        return replace(self, M=self.M + self.payload_dM, I=self.I + self.payload_dI, payload_dM=0.0, payload_dI=0.0)

    def payload_step_index(self, dt: float) -> int:
        """The first step k whose time ``k dt`` is at or after ``payload_t`` (within 1e-9 dt): the step from
        which the loaded mass and inertia hold.  Without a step, one beyond any run."""
        if not self.has_payload_step:
            return 2**62
        k = max(0, math.ceil(self.payload_t / dt - 1e-9))
        return k

    def mass_at(self, t: FloatLike, dt: float) -> tuple[FloatLike, FloatLike]:
        """Body mass and inertia in effect at sample times ``t`` (floats or arrays) of a run with step ``dt``."""
        loaded = np.asarray(t) >= self.payload_step_index(dt) * dt - 1e-9 * dt
        return (
            np.where(loaded, self.M + self.payload_dM, self.M),
            np.where(loaded, self.I + self.payload_dI, self.I),
        )


@dataclass(frozen=True)
class InitialState:
    """Initial state, deviations from static equilibrium, MODEL.md state order."""

    z_c: float
    z_c_dot: float
    phi: float
    phi_dot: float
    z_f: float
    z_f_dot: float
    z_r: float
    z_r_dot: float

    def as_tuple(self) -> tuple[float, ...]:
        return (self.z_c, self.z_c_dot, self.phi, self.phi_dot, self.z_f, self.z_f_dot, self.z_r, self.z_r_dot)


@dataclass(frozen=True)
class RoadParams:
    """Road profile (MODEL.md section 8).  ``csv_path`` is resolved to an absolute path when loaded."""

    type: str
    speed: float
    rear_delay: bool
    sine_amplitude: float
    sine_frequency: float
    bump_height: float
    bump_length: float
    bump_start: float
    iso_class: str
    iso_seed: int
    iso_n_min: float
    iso_n_max: float
    iso_n_count: int
    iso_fade_length: float
    csv_path: str
    csv_abscissa: str


@dataclass(frozen=True)
class ControllerParams:
    """Controller gains, bounds and initial estimates (MODEL.md sections 5, 6)."""

    algorithm: str
    k_1: float
    k_2: float
    k_3: float
    k_4: float
    gamma_1: float
    gamma_2: float
    kappa_1: float
    kappa_2: float
    forgetting: float
    regression: str
    filter_tau: float
    M_min: float
    M_max: float
    I_min: float
    I_max: float
    M_hat_0: float
    I_hat_0: float
    T_r: float
    c_sky: float


@dataclass(frozen=True)
class SimParams:
    """Timing: rate, RK4 substeps, duration and the mode of the node graph."""

    rate_hz: float
    substeps: int
    duration: float
    mode: str
    lockstep_timeout: float
    command_timeout: float

    @property
    def dt(self) -> float:
        """Fixed step h = 1/rate_hz [s]."""
        return 1.0 / self.rate_hz

    @property
    def steps(self) -> int:
        """Number of plant steps in the run (duration * rate, rounded)."""
        return round(self.duration * self.rate_hz)


@dataclass(frozen=True)
class Params:
    """All parameters of a run, plus where they came from."""

    vehicle: VehicleParams
    initial: InitialState
    road: RoadParams
    controller: ControllerParams
    sim: SimParams
    source: str = "<defaults>"

    def with_values(self, runnable: bool = True, **dotted: ParamValue) -> Params:
        """A copy with some values replaced, e.g. ``p.with_values(**{"controller.algorithm": "passive"})``.

        ``runnable=False`` skips the checks that only a run to come needs (see :func:`params_from_mapping`).

        Replacements are validated like a params file.
        """
        flat = self.flat()
        flat.update(dotted)
        return params_from_mapping(flat, self.source, runnable=runnable)

    def flat(self) -> dict[str, ParamValue]:
        """Every parameter as ``{dotted name: value}``."""
        out: dict[str, ParamValue] = {}
        for group in ("vehicle", "initial", "road", "controller", "sim"):
            obj = getattr(self, group)
            for f in fields(obj):
                out[f"{group}.{f.name}"] = getattr(obj, f.name)
        return out


_GROUPS: dict[str, type] = {
    "vehicle": VehicleParams,
    "initial": InitialState,
    "road": RoadParams,
    "controller": ControllerParams,
    "sim": SimParams,
}


def defaults() -> Params:
    """The seed scenario (MODEL.md section 10) with every default."""
    return params_from_mapping({}, "<defaults>")


def params_from_mapping(
    values: Mapping[str, object], source: str, base_dir: Path | None = None, runnable: bool = True
) -> Params:
    """Validate ``{dotted name: value}`` (missing names take their defaults) and build :class:`Params`.

    ``source`` names where the values came from (a file path) in error messages; ``base_dir``
    resolves a relative ``road.csv_path``.
    """
    for name in values:
        if name not in SPECS:
            hint = closest_name(name, list(SPECS))
            raise ParamError(
                source,
                name,
                "unknown parameter" + (f"; did you mean '{hint}'?" if hint else "; see doc/parameters.md"),
            )
    checked: dict[str, ParamValue] = {}
    for spec in SCHEMA:
        checked[spec.name] = spec.check(values[spec.name], source) if spec.name in values else spec.default
    csv_path = str(checked["road.csv_path"])
    if csv_path and base_dir is not None and not Path(csv_path).is_absolute():
        checked["road.csv_path"] = str((base_dir / csv_path).resolve())
    groups: dict[str, Any] = {}
    for group, cls in _GROUPS.items():
        groups[group] = cls(**{f.name: checked[f"{group}.{f.name}"] for f in fields(cls)})
    params = Params(source=source, **groups)
    _cross_check(params, source)
    if runnable:
        _check_runnable(params, source)
    return params


def _cross_check(p: Params, source: str) -> None:
    v = p.vehicle
    if not v.M + v.payload_dM > 0.0:
        raise ParamError(
            source, "vehicle.payload_dM", f"{v.payload_dM} leaves no body mass (vehicle.M = {v.M}); allowed: > {-v.M}"
        )
    if not v.I + v.payload_dI > 0.0:
        raise ParamError(
            source, "vehicle.payload_dI", f"{v.payload_dI} leaves no inertia (vehicle.I = {v.I}); allowed: > {-v.I}"
        )
    c = p.controller
    if not c.M_min < c.M_max:
        raise ParamError(source, "controller.M_min", f"{c.M_min} must be below controller.M_max = {c.M_max}")
    if not c.I_min < c.I_max:
        raise ParamError(source, "controller.I_min", f"{c.I_min} must be below controller.I_max = {c.I_max}")
    if not c.M_min <= c.M_hat_0 <= c.M_max:
        raise ParamError(
            source, "controller.M_hat_0", f"{c.M_hat_0} must lie in [M_min, M_max] = [{c.M_min}, {c.M_max}]"
        )
    if not c.I_min <= c.I_hat_0 <= c.I_max:
        raise ParamError(
            source, "controller.I_hat_0", f"{c.I_hat_0} must lie in [I_min, I_max] = [{c.I_min}, {c.I_max}]"
        )
    r = p.road
    if not r.iso_n_min < r.iso_n_max:
        raise ParamError(source, "road.iso_n_min", f"{r.iso_n_min} must be below road.iso_n_max = {r.iso_n_max}")
    if r.type == "csv":
        if not r.csv_path:
            raise ParamError(
                source, "road.csv_path", "road.type is 'csv' but no file is given; allowed: a CSV file path"
            )
        if not Path(r.csv_path).is_file():
            what = "is not a file" if Path(r.csv_path).exists() else "does not exist"
            raise ParamError(source, "road.csv_path", f"file '{r.csv_path}' {what}; allowed: an existing CSV file")
    s = p.sim
    if s.steps < 1:
        raise ParamError(source, "sim.duration", f"{s.duration} s at {s.rate_hz} Hz is less than one step")


#: realtime: the command the plant applies is normally 1-2 steps old (computed from the previous
#: state, then on its way); ``sim.command_timeout`` below this many steps makes the plant passive
#: most of the time.
MIN_COMMAND_TIMEOUT_STEPS = 3


def _check_runnable(p: Params, source: str) -> None:
    """Checks for a run to come, not for describing a recorded one (analysis of an older bag skips them)."""
    s = p.sim
    if abs(s.steps - s.duration * s.rate_hz) > 1e-9 * max(1.0, s.steps):
        raise ParamError(
            source,
            "sim.duration",
            f"{s.duration:g} s is not a whole number of steps at {s.rate_hz:g} Hz ({s.duration * s.rate_hz:.10g}); "
            f"allowed: a multiple of the step {1.0 / s.rate_hz:g} s, e.g. {s.steps / s.rate_hz:g}",
        )
    floor = MIN_COMMAND_TIMEOUT_STEPS / s.rate_hz
    if s.mode == "realtime" and s.command_timeout < floor:
        raise ParamError(
            source,
            "sim.command_timeout",
            f"{s.command_timeout:g} s is shorter than {MIN_COMMAND_TIMEOUT_STEPS} steps ({floor:g} s): the command the "
            "plant applies is normally 1-2 steps old, so it would be passive most of the time; allowed: at least "
            f"{floor:g} s",
        )


def live_change(params: Params, changes: Mapping[str, object], source: str) -> Params:
    """``params`` with some :data:`LIVE_PARAMETERS` changed, validated exactly as a params file is.

    :class:`ParamError` (one line: the parameter, the value, what is allowed) for an unknown name,
    one fixed for the run, or a value the params file could not hold either; ``params`` is not
    changed.  ``source`` names who asked in the error (e.g. ``ros2 param set``).
    """
    for name, value in changes.items():
        spec = SPECS.get(name)
        if spec is None:
            hint = closest_name(name, list(LIVE_PARAMETERS))
            raise ParamError(source, name, "unknown parameter" + (f"; did you mean '{hint}'?" if hint else ""))
        if spec.read_only:
            live = ", ".join(LIVE_PARAMETERS)
            raise ParamError(source, name, f"fixed for the run (give it in the params file); settable live: {live}")
        spec.check(value, source)
    flat: dict[str, object] = dict(params.flat())
    flat.update(changes)
    return replace(params_from_mapping(flat, source), source=params.source)


def read_params_sections(path: str | Path) -> dict[str, dict[str, object]]:
    """The sections of a ROS 2 params file, each flattened to ``{dotted name: value}`` (unvalidated values).

    Keys: ``/**`` and the node names of :data:`NODE_NAMES` that the file has (a leading ``/`` is
    dropped).  The file's structure is checked: :class:`ParamError` names what is wrong.
    """
    source = str(path)
    file = Path(path)
    if not file.is_file():
        raise ParamError(source, "", "params file not found" if not file.exists() else "params path is not a file")
    try:
        document = yaml.safe_load(file.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ParamError(source, "", f"malformed YAML{where}: {problem}") from None
    except UnicodeDecodeError:
        raise ParamError(source, "", "not a text (UTF-8) file") from None
    if document is None:
        raise ParamError(source, "", "empty params file; expected '/**: {ros__parameters: {...}}'")
    if not isinstance(document, dict):
        raise ParamError(source, "", "top level must be a mapping of node names ('/**' or a node name) to sections")
    sections: dict[str, dict[str, object]] = {}
    for key, section in document.items():
        name = str(key).lstrip("/") if str(key) != "/**" else "/**"
        if name not in ("/**", *NODE_NAMES):
            hint = closest_name(name, list(NODE_NAMES))
            raise ParamError(
                source,
                "",
                f"unknown node section '{key}'; allowed: /**, {', '.join(NODE_NAMES)}"
                + (f" (did you mean '{hint}'?)" if hint else ""),
            )
        if not isinstance(section, dict) or "ros__parameters" not in section:
            raise ParamError(source, "", f"section '{key}' must contain 'ros__parameters:'")
        body = section["ros__parameters"]
        if body is None:
            body = {}
        if not isinstance(body, dict):
            raise ParamError(source, "", f"'{key}.ros__parameters' must be a mapping of parameter names to values")
        sections.setdefault(name, {}).update(_flatten(body, "", source))
    return sections


def read_params_file(path: str | Path, node: str | None = None) -> dict[str, object]:
    """Read a ROS 2 params file into ``{dotted name: value}`` (unvalidated).

    Sections: ``/**`` applies to every node; a node name (optionally with a leading ``/``) to
    that node.  With ``node`` given, ``/**`` then that node's section are merged; without, ``/**``
    then every node section in :data:`NODE_NAMES` order (the offline simulation is all nodes).
    """
    sections = read_params_sections(path)
    order = ["/**"] + ([node] if node is not None else list(NODE_NAMES))
    merged: dict[str, object] = {}
    for name in order:
        merged.update(sections.get(name, {}))
    return merged


def _flatten(tree: Mapping[Any, Any], prefix: str, source: str) -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + ".", source))
        elif isinstance(value, list):
            raise ParamError(source, name, f"got a list {value!r}; allowed: a single value")
        else:
            out[name] = value
    return out


# ROS 2 node parameters that rclpy itself declares; a params file may set them.
ROS_BUILTIN_PARAMETERS: frozenset[str] = frozenset({"use_sim_time", "start_type_description_service"})


def load_params(
    path: str | Path, node: str | None = None, overrides: Mapping[str, object] | None = None, runnable: bool = True
) -> Params:
    """Read and validate a ROS 2 params file (see :func:`read_params_file`); ``overrides`` win.

    ``runnable=False``: the parameters of a recorded run, without the checks a run to come needs."""
    values = read_params_file(path, node)
    for builtin in ROS_BUILTIN_PARAMETERS:
        values.pop(builtin, None)
    if overrides:
        values.update(overrides)
    return params_from_mapping(values, str(path), base_dir=Path(path).resolve().parent, runnable=runnable)


def dump_params_yaml(params: Params) -> str:
    """Render ``params`` as a ROS 2 params file (``/**`` section, nested names)."""
    tree: dict[str, Any] = {}
    for name, value in params.flat().items():
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return yaml.safe_dump({"/**": {"ros__parameters": tree}}, sort_keys=False)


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


if __name__ == "__main__":  # pragma: no cover - documentation helper
    import sys

    if "--markdown" in sys.argv:
        print(markdown_table())
    else:
        print(dump_params_yaml(defaults()))
