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
inner loop is generated Python on plain floats (:mod:`~halfcar_ros.core.plant_codegen`; numpy
only at the API edges), because the plant step is on the lockstep graph's critical path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from halfcar_ros.core.params import Params, VehicleParams
from halfcar_ros.core.plant_codegen import RowFn, State8, StepFn, make_accelerations, make_row_values, make_stepper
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
        self._acc = make_accelerations(vehicle)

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
        self._step = make_stepper(params.vehicle, self.h, self.substeps)
        self._row = make_row_values(params.vehicle)
        self._umax = params.vehicle.u_max
        #: the payload step (MODEL.md section 3a): from step ``payload_step`` on, the loaded equations
        self.payload_step = params.vehicle.payload_step_index(self.h)
        self._loaded: tuple[StepFn, RowFn] | None = None
        if params.vehicle.has_payload_step:
            loaded = params.vehicle.loaded()
            self._loaded = (make_stepper(loaded, self.h, self.substeps), make_row_values(loaded))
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
