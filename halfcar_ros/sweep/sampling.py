"""Random points over parameter ranges: Monte Carlo, Latin hypercube or Sobol (scipy.stats.qmc).

Each range is one dimension of the unit cube: a float range maps ``u`` to ``low + u (high - low)``,
an integer range to ``low + floor(u (high - low + 1))``, a choice to ``choices[floor(u n)]``.
The same method, count and seed give the same points (a sweep's resume relies on it).  Sobol
points are scrambled (seeded); a count that is not a power of two loses their balance property,
which scipy warns about, so the count is kept as given and the warning silenced.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.stats import qmc

from halfcar_ros.core.params import ParamValue

METHODS: tuple[str, ...] = ("montecarlo", "lhs", "sobol")


@dataclass(frozen=True)
class Range:
    """One sampled parameter: ``[low, high]`` (float or integer) or a tuple of choices."""

    name: str
    low: float | int | None = None
    high: float | int | None = None
    choices: tuple[ParamValue, ...] | None = None

    def value(self, u: float) -> ParamValue:
        """The parameter value at the unit-cube coordinate ``u`` in [0, 1)."""
        if self.choices is not None:
            return self.choices[min(int(u * len(self.choices)), len(self.choices) - 1)]
        assert self.low is not None and self.high is not None
        if isinstance(self.low, int) and isinstance(self.high, int):
            return min(self.low + math.floor(u * (self.high - self.low + 1)), self.high)
        return float(self.low + u * (float(self.high) - float(self.low)))


def unit_points(method: str, dimensions: int, count: int, seed: int) -> npt.NDArray[np.float64]:
    """``count`` points in the unit cube ``[0, 1)^dimensions`` by ``method``."""
    if method == "montecarlo":
        return np.random.default_rng(seed).random((count, dimensions))
    if method == "lhs":
        return np.asarray(qmc.LatinHypercube(d=dimensions, seed=seed).random(count))
    if method == "sobol":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return np.asarray(qmc.Sobol(d=dimensions, scramble=True, seed=seed).random(count))
    raise ValueError(f"unknown sampling method '{method}'; allowed: {', '.join(METHODS)}")


def sample_points(ranges: Sequence[Range], method: str, count: int, seed: int) -> list[dict[str, ParamValue]]:
    """``count`` parameter sets ``{name: value}`` over ``ranges``."""
    cube = unit_points(method, len(ranges), count, seed)
    return [{r.name: r.value(float(u)) for r, u in zip(ranges, row, strict=True)} for row in cube]
