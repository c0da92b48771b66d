"""SCHED_FIFO and CPU pinning for a node's process: taken before ``rclpy.init`` (the DDS threads inherit
both); SCHED_FIFO is dropped at the end."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Set

from halfcar_ros.nodes.local_params import AUTO_CPU_BY_NODE, AUTO_FIFO_BY_NODE


def fifo_priority(node_name: str, requested: int, mode: str) -> int:
    """The SCHED_FIFO priority a node runs at: ``requested`` (0: none), or for -1 (auto) its
    :data:`~halfcar_ros.nodes.local_params.AUTO_FIFO_BY_NODE` priority in realtime, none in lockstep."""
    if requested < 0:
        return AUTO_FIFO_BY_NODE.get(node_name, 0) if mode == "realtime" else 0
    return requested


def auto_cpus(node_names: Iterable[str], mode: str, allowed: Set[int]) -> set[int] | None:
    """The CPU the process of ``node_names`` is pinned to with ``cpu_affinity`` auto, None for no pinning.

    Realtime only, and only where the process may use two CPUs or more: the last of ``allowed`` for
    the plant's side of :data:`~halfcar_ros.nodes.local_params.AUTO_CPU_BY_NODE`, the one before it for
    the other side.  A process of several nodes goes with the plant's side if any of them is on it.
    """
    sides = [AUTO_CPU_BY_NODE[name] for name in node_names if name in AUTO_CPU_BY_NODE]
    cpus = sorted(allowed)
    if mode != "realtime" or not sides or len(cpus) < 2:
        return None
    return {cpus[-1 - min(sides)]}


def take_cpus(cpus: set[int] | None) -> str:
    """Pin every thread of this process to ``cpus`` (the threads started later inherit it); the start-up
    line's note of what happened ("" for None).  The threads that exist already are the interpreter's
    and those of the libraries imported so far (numpy's BLAS pool)."""
    if cpus is None:
        return ""
    listed = ",".join(str(cpu) for cpu in sorted(cpus))
    try:
        for tid in os.listdir("/proc/self/task"):  # the calling thread among them
            with contextlib.suppress(ProcessLookupError):  # a thread that has ended meanwhile
                os.sched_setaffinity(int(tid), cpus)
    except (OSError, AttributeError) as exc:
        return f"CPU {listed} not permitted ({exc}); every CPU"
    return f"CPU {listed}"


def fifo_permitted() -> bool:
    """Whether this process may take SCHED_FIFO (root, or CAP_SYS_NICE with an RT limit); it keeps its policy."""
    try:
        policy = os.sched_getscheduler(0)
        params = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, policy, params)
    except (OSError, AttributeError):
        return False
    return True


def take_fifo(priority: int) -> str:
    """Put this process under SCHED_FIFO ``priority``; the start-up line's note of what happened ("" for 0)."""
    if not priority:
        return ""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} not permitted ({exc}); normal scheduling"
    return f"SCHED_FIFO priority {priority}"


def drop_realtime_priority() -> int:
    """Put every thread of this process (the DDS threads too) back to normal scheduling.

    SCHED_FIFO is set before ``rclpy.init`` so that the middleware's threads inherit it; once the
    loop is over, the acknowledgement wait and the teardown run under normal scheduling, where
    no thread of the process can starve another on its core (a realtime plant's teardown was the
    one that hung in CI).  Returns how many threads were changed.
    """
    changed = 0
    try:
        tids = [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        with contextlib.suppress(OSError):
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                changed += 1
    return changed
