"""The grid file of a sweep: base params file, controllers, axes; validated, expanded into scenarios.

A grid file (YAML)::

    base: halfcar.yaml                 # ROS 2 params file, relative to the grid file
    controllers: [passive, conventional, composite]
    fixed: {sim.duration: 5.0}         # optional: values every scenario gets
    chunk: 8                           # optional: scenarios per task (default 8)
    axes:                              # optional: a Cartesian grid, in this order
      vehicle.M: [900.0, 1100.0, 1450.0]
      controller.gamma_1@conventional: [1.0e-5, 1.0e-3]     # only the conventional runs get it
      road:                            # a named axis: each value sets several parameters
        - {road.type: iso8608, road.iso_class: A}
        - {road.type: bump, label: bump}   # optional label (default: the values, space-separated)
    sample:                            # optional: random points, crossed with the axes
      method: sobol                    # montecarlo, lhs (Latin hypercube) or sobol
      count: 64
      seed: 1
      ranges:
        vehicle.I: [400.0, 800.0]      # a float range: uniform on [low, high]
        road.iso_seed: [1, 1000]       # an integer range: integers in [low, high]
        road.iso_class: {choices: [A, B, C]}

A parameter name may end in ``@controller``: the value then applies to that controller's runs only
(the gains of one law).  Scenario ``i`` is the ``i // n_grid``-th sampled point with the
``i % n_grid``-th Cartesian point (:func:`scenario_values`).  Every value, range end and choice
is checked like a params file value, and every scenario x controller as a whole params set
(:meth:`Grid.validate`): a bad one raises :class:`ParamError`, one line naming the grid file and
the parameter.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from halfcar_ros.core.params import (
    ALGORITHMS,
    PAPER_ALGORITHMS,
    SPECS,
    ParamError,
    Params,
    ParamValue,
    closest_name,
    load_params,
    params_from_mapping,
)
from halfcar_ros.sweep.results import Task, run_values
from halfcar_ros.sweep.sampling import METHODS, Range, sample_points

_KEYS = ("base", "controllers", "fixed", "chunk", "axes", "sample")


@dataclass(frozen=True)
class Axis:
    """One Cartesian axis: its name (a parameter, or a label for a set of parameters) and its points."""

    name: str
    points: tuple[dict[str, ParamValue], ...]  # each point: {parameter[@controller]: value}
    labels: tuple[ParamValue, ...]  # what the results' column shows for each point


@dataclass
class Grid:
    """A parsed grid file (see the module docstring)."""

    source: str
    base: Params
    base_values: dict[str, ParamValue]
    base_dir: str
    controllers: tuple[str, ...]
    fixed: dict[str, ParamValue]
    axes: tuple[Axis, ...]
    ranges: tuple[Range, ...] = ()
    method: str = ""
    count: int = 0
    seed: int = 0
    chunk: int = 8
    digest: str = ""
    _samples: list[dict[str, ParamValue]] = field(default_factory=list)

    @property
    def grid_size(self) -> int:
        return math.prod(len(a.points) for a in self.axes)

    @property
    def size(self) -> int:
        """Number of scenarios (each run once per controller)."""
        return self.grid_size * max(1, len(self._samples))

    @property
    def columns(self) -> tuple[str, ...]:
        """The axis columns of the results: Cartesian axes, then sampled ranges."""
        return tuple(a.name for a in self.axes) + tuple(r.name for r in self.ranges)

    def scenario_values(self, index: int) -> tuple[dict[str, ParamValue], dict[str, ParamValue]]:
        """(parameter values ``{name[@controller]: value}``, axis labels ``{column: value}``) of scenario ``index``."""
        sample, point = divmod(index, self.grid_size)
        values: dict[str, ParamValue] = dict(self.fixed)
        labels: dict[str, ParamValue] = {}
        for axis in reversed(self.axes):
            point, j = divmod(point, len(axis.points))
            values.update(axis.points[j])
            labels[axis.name] = axis.labels[j]
        if self._samples:
            values.update(self._samples[sample])
            labels.update({r.name: self._samples[sample][r.name] for r in self.ranges})
        return values, {c: labels[c] for c in self.columns}

    def run_values(self, values: Mapping[str, ParamValue], controller: str) -> dict[str, ParamValue]:
        """The flat parameter values of one run (:func:`halfcar_ros.sweep.results.run_values`)."""
        return run_values(self.base_values, values, controller)

    def run_params(self, values: Mapping[str, ParamValue], controller: str) -> Params:
        return params_from_mapping(self.run_values(values, controller), self.source, Path(self.base_dir))

    def validate(self) -> None:
        """Every scenario x controller as a whole params set (cross checks: bounds, estimates, CSV files)."""
        for index in range(self.size):
            values, _ = self.scenario_values(index)
            for controller in self.controllers:
                try:
                    self.run_params(values, controller)
                except ParamError as exc:
                    where = ", ".join(f"{k} = {v}" for k, v in values.items() if k not in self.fixed)
                    raise ParamError(
                        self.source, exc.param, f"{exc.message} (scenario {index}: {where}; {controller})"
                    ) from None

    def indices(self) -> Iterator[int]:
        return iter(range(self.size))


def _check_name(name: str, source: str) -> str:
    param, _, scope = name.partition("@")
    if param not in SPECS:
        hint = closest_name(param, list(SPECS))
        raise ParamError(source, name, "unknown parameter" + (f"; did you mean '{hint}'?" if hint else ""))
    if scope and scope not in ALGORITHMS:
        raise ParamError(source, name, f"unknown controller '@{scope}'; allowed: @{', @'.join(ALGORITHMS)}")
    if param == "controller.algorithm":
        raise ParamError(source, name, "the controllers are set by 'controllers:', not by an axis")
    return param


def check_value(name: str, value: object, source: str) -> ParamValue:
    """``value`` checked as the params file value of ``name`` (``name@controller`` allowed)."""
    return SPECS[_check_name(name, source)].check(value, source)


def _axis(name: str, raw: object, source: str) -> Axis:
    if not isinstance(raw, list) or not raw:
        raise ParamError(source, name, f"axis must be a non-empty list of values, got {raw!r}")
    if name in SPECS or "@" in name:
        points = tuple({name: check_value(name, v, source)} for v in raw)
        return Axis(name, points, tuple(p[name] for p in points))
    if "." in name:
        _check_name(name, source)  # a misspelt parameter gets its hint
    out: list[dict[str, ParamValue]] = []
    labels: list[ParamValue] = []
    for item in raw:
        if not isinstance(item, dict) or not item:
            raise ParamError(source, name, f"each value of the named axis '{name}' must map parameters to values")
        label = item.get("label")
        point = {str(k): check_value(str(k), v, source) for k, v in item.items() if k != "label"}
        out.append(point)
        labels.append(str(label) if label is not None else " ".join(str(v) for v in point.values()))
    return Axis(name, tuple(out), tuple(labels))


def _mapping(document: Mapping[str, Any], key: str, source: str) -> dict[str, Any]:
    value = document.get(key) or {}
    if not isinstance(value, dict):
        raise ParamError(source, "", f"'{key}:' must be a mapping, got {value!r}")
    return value


def load_grid(path: str | Path) -> Grid:
    """Read, check and expand a grid file; :class:`ParamError` (one line) on anything wrong."""
    source = str(path)
    file = Path(path)
    if not file.is_file():
        raise ParamError(source, "", "grid file not found" if not file.exists() else "grid path is not a file")
    text = file.read_text(encoding="utf-8")
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamError(source, "", f"malformed YAML: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(document, dict):
        raise ParamError(source, "", "a grid file is a mapping with base, controllers, axes and/or sample")
    for key in document:
        if key not in _KEYS:
            raise ParamError(source, "", f"unknown key '{key}'; allowed: {', '.join(_KEYS)}")
    if not isinstance(document.get("base"), str):
        raise ParamError(source, "", "'base:' must name the params file (relative to the grid file)")
    base_path = (file.resolve().parent / document["base"]).resolve()
    controllers = document.get("controllers") or list(PAPER_ALGORITHMS)
    if not isinstance(controllers, list) or any(c not in ALGORITHMS for c in controllers) or not controllers:
        raise ParamError(source, "", f"'controllers:' must list some of {', '.join(ALGORITHMS)}, got {controllers!r}")
    fixed = {str(k): check_value(str(k), v, source) for k, v in _mapping(document, "fixed", source).items()}
    axes = tuple(_axis(str(k), v, source) for k, v in _mapping(document, "axes", source).items())
    base = load_params(base_path, node="simulate", overrides={k: v for k, v in fixed.items() if "@" not in k})
    chunk = document.get("chunk", 8)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or not 1 <= chunk <= 10000:
        raise ParamError(source, "", f"'chunk:' must be an integer in [1, 10000], got {chunk!r}")
    grid = Grid(
        source=source,
        base=base,
        base_values=base.flat(),
        base_dir=str(base_path.parent),
        controllers=tuple(dict.fromkeys(controllers)),
        fixed=fixed,
        axes=axes,
        chunk=chunk,
    )
    sample = _mapping(document, "sample", source)
    if sample:
        _add_samples(grid, sample, source)
    names = [n for a in grid.axes for p in a.points[:1] for n in p] + [r.name for r in grid.ranges]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ParamError(source, twice[0], "set by more than one axis or range")
    digest = hashlib.sha256(text.encode() + base_path.read_bytes()).hexdigest()[:16]
    grid.digest = digest
    return grid


def _add_samples(grid: Grid, sample: Mapping[str, Any], source: str) -> None:
    method = sample.get("method")
    if method not in METHODS:
        raise ParamError(source, "", f"'sample: method:' must be one of {', '.join(METHODS)}, got {method!r}")
    count, seed = sample.get("count"), sample.get("seed", 0)
    for what, value in (("count", count), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (1 if what == "count" else 0):
            raise ParamError(
                source,
                "",
                f"'sample: {what}:' must be a {'positive' if what == 'count' else 'non-negative'} integer, "
                f"got {value!r}",
            )
    ranges_raw = sample.get("ranges")
    if not isinstance(ranges_raw, dict) or not ranges_raw:
        raise ParamError(source, "", "'sample: ranges:' must map parameters to [low, high] or {choices: [...]}")
    ranges = []
    for name, spec in ranges_raw.items():
        name = str(name)
        choices = spec.get("choices") if isinstance(spec, dict) and list(spec) == ["choices"] else None
        if isinstance(choices, list) and choices:
            ranges.append(Range(name, choices=tuple(check_value(name, v, source) for v in choices)))
        elif isinstance(spec, list) and len(spec) == 2:
            low, high = (check_value(name, v, source) for v in spec)
            if isinstance(low, (bool, str)) or isinstance(high, (bool, str)) or not low < high:
                raise ParamError(source, name, f"range {spec!r} must be two numbers, low < high")
            ranges.append(Range(name, low=low, high=high))
        else:
            raise ParamError(source, name, f"range must be [low, high] or {{choices: [...]}}, got {spec!r}")
    grid.ranges = tuple(ranges)
    grid.method, grid.count, grid.seed = str(method), int(count), int(seed)  # type: ignore[arg-type]
    grid._samples = sample_points(grid.ranges, grid.method, grid.count, grid.seed)


def chunk_count(grid: Grid) -> int:
    """Number of tasks: ``grid.chunk`` scenarios each (the last one may have fewer)."""
    return -(-grid.size // grid.chunk)


def make_task(grid: Grid, chunk: int) -> Task:
    """Task ``chunk``: scenarios ``chunk * grid.chunk`` onwards, self-contained for a worker."""
    first = chunk * grid.chunk
    return task_of(grid, chunk, range(first, min(first + grid.chunk, grid.size)))


def task_of(grid: Grid, chunk: int, indices: Iterable[int]) -> Task:
    """A task (numbered ``chunk``) of the scenarios ``indices``, self-contained for a worker."""
    scenarios = tuple((i, *grid.scenario_values(i)) for i in indices)
    return Task(chunk, grid.source, grid.base_values, grid.base_dir, grid.controllers, scenarios)
