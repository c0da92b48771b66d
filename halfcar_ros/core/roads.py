"""The road a run drives on: :func:`make_road` from ``params.road``, and the closed-form roads.

``make_road(params)`` builds a :class:`~halfcar_ros.core.road_profile.RoadProfile` from
``params.road`` (and the wheelbase ``a + b`` of ``params.vehicle``): ``sine`` (the seed road),
``bump`` and ``flat``, defined here; ``iso8608`` (:mod:`~halfcar_ros.core.iso_road`) and ``csv``
(:mod:`~halfcar_ros.core.csv_road`).  With ``road.rear_delay`` the rear wheel meets the front
wheel's road ``(a + b)/V`` later.  The formulas and the choices behind them are in MODEL.md
sections 8 and 12.
"""

from __future__ import annotations

import math

import numpy as np

from halfcar_ros.core.csv_road import CsvRoad
from halfcar_ros.core.iso_road import IsoRoad
from halfcar_ros.core.params import ParamError, Params, RoadParams
from halfcar_ros.core.road_profile import FloatArray, RoadProfile


class FlatRoad(RoadProfile):
    """Level road, z = 0."""

    kind = "flat"

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        return np.zeros_like(t), np.zeros_like(t)


class SineRoad(RoadProfile):
    """The seed road ``z(t) = A sin(2 pi f t)`` for t >= 0 (0 before)."""

    kind = "sine"

    def __init__(self, amplitude: float, frequency: float, delay: float) -> None:
        super().__init__(delay)
        self.amplitude = float(amplitude)
        self.frequency = float(frequency)

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        w = 2.0 * math.pi * self.frequency
        return self.amplitude * np.sin(w * t), self.amplitude * w * np.cos(w * t)


class BumpRoad(RoadProfile):
    """One-cosine bump of height A, length L [m] at speed V [m/s], met by the front wheel at t_0 [s]."""

    kind = "bump"

    def __init__(self, height: float, length: float, speed: float, start: float, delay: float) -> None:
        super().__init__(delay)
        self.height = float(height)
        self.length = float(length)
        self.speed = float(speed)
        self.start = float(start)

    @property
    def duration(self) -> float:
        """Time the wheel spends on the bump, L/V [s]."""
        return self.length / self.speed

    def _front(self, t: FloatArray, left: bool) -> tuple[FloatArray, FloatArray]:
        w = 2.0 * math.pi * self.speed / self.length
        s = t - self.start
        on = (s >= 0.0) & (s <= self.duration)
        z = 0.5 * self.height * (1.0 - np.cos(w * s))
        zd = 0.5 * self.height * w * np.sin(w * s)
        return np.where(on, z, 0.0), np.where(on, zd, 0.0)


def rear_delay(params: Params) -> float:
    """The rear wheel's delay tau [s]: (a + b)/V with ``road.rear_delay``, else 0."""
    return (params.vehicle.a + params.vehicle.b) / params.road.speed if params.road.rear_delay else 0.0


def road_coverage_warning(road: RoadProfile, params: Params) -> str | None:
    """One line if a CSV road's data ends before the run does (its height is then held), else None.

    The front wheel reads the road at ``t`` up to ``sim.duration``; the rear wheel ``tau`` later
    on the same data, so the front wheel decides.
    """
    if not isinstance(road, CsvRoad):
        return None
    end = float(road.t_knots[-1])
    duration = params.sim.duration
    if end >= duration - 1e-9:
        return None
    where = f"x = {end * road.speed:g} m at V = {road.speed:g} m/s, " if road.abscissa == "distance" else ""
    return (
        f"road.csv_path {road.path}: the profile ends at t = {end:g} s ({where}front wheel) and the run lasts "
        f"{duration:g} s: the height is held at {float(road.z_knots[-1]):g} m over the last {duration - end:g} s"
    )


def make_road(params: Params) -> RoadProfile:
    """The :class:`RoadProfile` described by ``params.road`` (type sine, bump, iso8608, csv or flat)."""
    r: RoadParams = params.road
    tau = rear_delay(params)
    if r.type == "sine":
        return SineRoad(r.sine_amplitude, r.sine_frequency, tau)
    if r.type == "bump":
        return BumpRoad(r.bump_height, r.bump_length, r.speed, r.bump_start, tau)
    if r.type == "iso8608":
        return IsoRoad(
            r.iso_class, r.iso_seed, r.iso_n_min, r.iso_n_max, r.iso_n_count, r.speed, tau, r.iso_fade_length
        )
    if r.type == "csv":
        try:
            return CsvRoad(r.csv_path, r.csv_abscissa, r.speed, tau)
        except ParamError as exc:  # the file's own error, and which parameter named the file
            raise ParamError(exc.source, exc.param, f"{exc.message} (the road.csv_path of {params.source})") from None
    if r.type == "flat":
        return FlatRoad(tau)
    raise ParamError(params.source, "road.type", f"got '{r.type}'; allowed: sine, bump, iso8608, csv, flat")
