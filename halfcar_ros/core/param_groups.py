"""The typed views of a run's parameters: one frozen dataclass per section, and :class:`Params` over them.

Each field is the parameter of the same dotted name (``vehicle.M`` is ``Params.vehicle.M``);
the values are validated before these are built (:mod:`halfcar_ros.core.param_validation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Union

import numpy as np
import numpy.typing as npt

from halfcar_ros.core.param_spec import ParamValue

FloatLike = Union[float, npt.NDArray[np.float64]]  # noqa: UP007 - runtime alias, Python 3.10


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
        # validation builds Params, so it is imported when first needed rather than at module load
        from halfcar_ros.core.param_validation import params_from_mapping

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
