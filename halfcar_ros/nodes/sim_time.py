"""lockstep sim time for the nodes that receive the plant's states: the ``t`` of the newest state."""

from __future__ import annotations

from typing import Any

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
