"""lockstep sim time for the nodes that receive the plant's states: the ``t`` of the newest state."""

from __future__ import annotations

from typing import Any

from rclpy.clock_type import ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

#: lockstep: the topic whose ``t`` field drives the sim time of the nodes that use it.
SIM_TIME_TOPIC = "/halfcar/state"


def sim_time_from_state(node: Any) -> Any:
    """lockstep sim time without a ``/clock`` subscription: the node's clock, or None (keep /clock).

    ``use_sim_time`` is true and the node's ROS clock runs on sim time, but it is set from the
    ``t`` of the ``/halfcar/state`` rows the node receives instead of by rclpy's ``TimeSource``
    subscription to ``/clock``, which is removed here: the time the plant's ``/clock`` carries at
    step k, on every step, without a ``/clock`` message (deserialised, dispatched, called back) per
    step.  Only a node that receives ``/halfcar/state`` may use this (controller, power_monitor);
    if rclpy's internals differ (no ``_time_source._clock_sub``), the ``/clock`` subscription stays.
    """
    source = getattr(node, "_time_source", None)
    sub = getattr(source, "_clock_sub", None)
    if sub is None:
        return None
    node.destroy_subscription(sub)
    source._clock_sub = None  # type: ignore[union-attr]
    return node.get_clock()


class SimTimeSetter:
    """``set(t)``: the clock reads ``t`` [s] (ROS time override), straight on the clock's C handle.

    What ``clock.set_ros_time_override(Time(nanoseconds=...))`` does, without the ``Time`` object and
    its checks: the lockstep controller and power monitor set it once per step.
    """

    def __init__(self, clock: Any) -> None:
        self._handle = clock.handle
        self._point = _rclpy.rcl_time_point_t
        self._ros_time = ClockType.ROS_TIME

    def set(self, t: float) -> None:
        handle = self._handle
        with handle:
            handle.set_ros_time_override(self._point(round(t * 1e9), self._ros_time))
