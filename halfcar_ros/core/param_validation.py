"""Validation: ``{dotted name: value}`` checked against the schema and across parameters into :class:`Params`.

Missing names take their defaults; an unknown name, a value out of range or an inconsistent set
(bounds crossed, no whole number of steps, a missing CSV road) raises :class:`ParamError`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from halfcar_ros.core.param_groups import (
    ControllerParams,
    InitialState,
    Params,
    RoadParams,
    SimParams,
    VehicleParams,
)
from halfcar_ros.core.param_schema import LIVE_PARAMETERS, SCHEMA, SPECS
from halfcar_ros.core.param_spec import ParamError, ParamValue, closest_name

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
