"""The realtime plant's command: a zero-order hold of the newest one, and passive while it is too old.

At step k (time t_k) the plant applies the newest command it has.  Its *age* is ``t_k - t_cmd``,
where ``t_cmd`` is the ``t`` field of the command (the time of the state it was computed from;
before any command, 0), so in normal operation it is one period.  While the age exceeds
``sim.command_timeout`` the plant applies u = 0 (passive fallback).  This class keeps that rule
and its record: every step's age, the fallback steps and their windows.  :func:`applied_not_recorded`
reads the rule backwards: from the states, which commands the plant applied, and which of them a
recording lacks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from halfcar_ros.core.params import Params
from halfcar_ros.topics import FloatArray

#: Fallback windows kept with their times (later ones are counted only).
WINDOWS_KEPT = 1000


@dataclass(frozen=True)
class Applied:
    """What the plant applies over one step."""

    u_f: float
    u_r: float
    age: float
    fallback: bool
    #: this step begins (True) or ends (False) a fallback episode; None: neither
    change: bool | None


class CommandHold:
    """Zero-order hold with passive fallback (see the module docstring)."""

    def __init__(self, params: Params) -> None:
        self.timeout = params.sim.command_timeout
        self.h = params.sim.dt
        # preallocated and written (not calloc): flat memory in long runs
        self.ages = np.full(params.sim.steps + 1, 0.0)
        self.steps = 0
        self.fallback_steps = 0
        self.episodes = 0
        self.windows: list[list[float]] = []  # [start, end] [s]
        self._in_fallback = False

    def apply(self, k: int, t: float, command: tuple[float, ...] | None) -> Applied:
        """The input over step k (from t): the command's ``u_f, u_r`` (fields 2, 3), or 0 when it is too old."""
        age = t - (command[0] if command is not None else 0.0)
        fallback = age > self.timeout  # before the first command, the first steps are not late yet
        self.ages[k] = age
        self.steps = k + 1
        change: bool | None = None
        if fallback:
            self.fallback_steps += 1
            if not self._in_fallback:
                change = True
                self.episodes += 1
                if len(self.windows) < WINDOWS_KEPT:
                    self.windows.append([t, t + self.h])
            elif len(self.windows) == self.episodes:
                self.windows[-1][1] = t + self.h
        elif self._in_fallback:
            change = False
        self._in_fallback = fallback
        if fallback or command is None:
            return Applied(0.0, 0.0, age, fallback, change)
        return Applied(command[2], command[3], age, False, change)

    def report(self) -> dict[str, object]:
        """The summary's command-age and fallback figures."""
        ages = self.ages[: max(self.steps, 1)]
        return {
            "command_age_p50_ms": float(np.percentile(ages, 50) * 1e3),
            "command_age_p99_ms": float(np.percentile(ages, 99) * 1e3),
            "command_age_max_ms": float(ages.max() * 1e3),
            "fallback_steps": self.fallback_steps,
            "fallback_episodes": self.episodes,
            "fallback_windows": self.windows[:100],
        }


def applied_not_recorded(
    t: FloatArray, age: FloatArray, fallback: FloatArray, command_t: FloatArray, h: float
) -> FloatArray:
    """The ``t`` of every command the plant applied, by its states, that ``command_t`` lacks (sorted).

    State k carries the age and fallback flag of the step before it (from ``t_k - h``), so its
    command is the one of ``t = t_k - h - age`` unless the step was passive.  Times are compared on
    the step grid (``round(t / h)``).  Commands of t < h/2 are left out: a step before any command
    has the age of one of t = 0 too.  A recording whose ``command_t`` lacks some lost commands the
    plant had received (e.g. the last ones of a writer killed while the recorder was behind).
    """
    held = (np.asarray(t, dtype=np.float64) - h) - np.asarray(age, dtype=np.float64)
    held = held[(np.asarray(fallback, dtype=np.float64) < 0.5) & (held > h / 2)]
    wanted = np.unique(np.round(held / h))
    have = np.round(np.asarray(command_t, dtype=np.float64) / h)
    return np.asarray(wanted[~np.isin(wanted, have)] * h, dtype=np.float64)


def unrecorded_text(lacking: FloatArray) -> str:
    """One line on :func:`applied_not_recorded`'s commands (not empty)."""
    return (
        f"the bag lacks {lacking.size} commands the plant applied (t = {lacking[0]:.3f} to {lacking[-1]:.3f} s; "
        "a writer killed before the recorder had them loses its last ones)"
    )
