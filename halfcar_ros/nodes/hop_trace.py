"""Timestamps at the hops of the lockstep critical path (plant -> controller -> plant), off by default.

With ``HALFCAR_HOP_TRACE=DIR`` in its environment, a process keeps, for each point of :data:`POINTS`
and each step k, the first time (``time.perf_counter_ns``: CLOCK_MONOTONIC, one clock for every
process of the machine) the node passed it, 0 for a step that did not, in preallocated arrays, and
writes ``DIR/<point>.npy`` at exit.  Without it, :func:`mark` does nothing.  ``scripts/hop_trace.py``
turns the files into the table of where a step's time goes (doc/performance.md).
"""

from __future__ import annotations

import atexit
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt

#: The environment variable naming the folder the traces go to.
ENV = "HALFCAR_HOP_TRACE"
#: Steps kept per point (later steps are not traced).
CAPACITY = 200_000
#: The points, in the order a step passes them.
POINTS: tuple[str, ...] = (
    "plant_state_publish",  # the plant starts publishing state k
    "plant_state_published",  # its publish call returned
    "controller_woke",  # the controller's loop woke, waiting for state k (none if taken in the pass before)
    "controller_state_taken",  # state k taken, decoded and checked: the law starts
    "controller_command_publish",  # the law is done: the command for step k goes out
    "controller_command_published",  # its publish call returned
    "plant_woke",  # the plant's loop woke for the command of step k (none if taken in the pass before)
    "plant_command_taken",  # the command of step k taken and accepted
    "plant_advanced",  # step k integrated: the state k + 1 is next
)


class Trace:
    """First time per point and step, written to ``folder`` by :meth:`write`."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.stamps = {point: np.zeros(CAPACITY, dtype=np.int64) for point in POINTS}

    def mark(self, point: str, k: int) -> None:
        stamps = self.stamps[point]
        if 0 <= k < CAPACITY and not stamps[k]:
            stamps[k] = time.perf_counter_ns()

    def write(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        for point, stamps in self.stamps.items():
            if stamps.any():
                np.save(self.folder / f"{point}.npy", stamps)


def load(folder: Path) -> dict[str, npt.NDArray[np.int64]]:
    """The points a traced run wrote to ``folder`` (ns; 0 where a step did not pass the point)."""
    return {point: np.load(folder / f"{point}.npy") for point in POINTS if (folder / f"{point}.npy").exists()}


def _off(_point: str, _k: int) -> None:
    """:func:`mark` without ``HALFCAR_HOP_TRACE``."""


def _from_environment() -> Callable[[str, int], None]:
    folder = os.environ.get(ENV)
    if not folder:
        return _off
    trace = Trace(Path(folder))
    atexit.register(trace.write)
    return trace.mark


#: ``mark(point, k)``: note that this process passed ``point`` (one of :data:`POINTS`) at step ``k``.
mark: Callable[[str, int], None] = _from_environment()
