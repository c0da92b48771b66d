"""The realtime plant's command: a zero-order hold of the newest one, and passive while it is too old.

At step k (time t_k) the plant applies the newest command it has.  Its *age* is ``t_k - t_cmd``,
where ``t_cmd`` is the ``t`` field of the command (the time of the state it was computed from;
before any command, 0), so in normal operation it is one period.  While the age exceeds
``sim.command_timeout`` the plant applies u = 0 (passive fallback).  This class keeps that rule
and its record: every step's age, the fallback steps and their windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from halfcar_ros.core.params import Params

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
