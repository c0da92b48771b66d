"""One parameter's spec: its type, range and choices, the one-line error, and name suggestions.

A :class:`ParamSpec` checks a value the way ROS 2 does (no integer-to-double coercion) and states
what it allows; :class:`ParamError` is the one-line message naming the file, the parameter and
what is allowed, which the command-line entry points turn into exit code 2.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Union

ParamValue = Union[bool, int, float, str]  # noqa: UP007 - runtime alias, Python 3.10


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
