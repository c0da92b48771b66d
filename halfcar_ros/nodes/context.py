"""An initialised rclpy Context for code that starts its own nodes: its domain, discovery kept local.

Every code path that starts nodes sets a run-specific domain and keeps discovery on this machine
(``LOCALHOST``) or inside the process (``OFF``); the variable is set only for ``rclpy.init`` and
restored after it.  The package's DDS profile is loaded too (effective for the process's first init).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from halfcar_ros.nodes.middleware import use_halfcar_dds_profile


def ros_context(domain_id: int | None, discovery: str = "LOCALHOST", args: Sequence[str] = ()) -> Any:
    """A new ``rclpy.Context``, initialised on ``domain_id`` with ROS_AUTOMATIC_DISCOVERY_RANGE ``discovery``."""
    import rclpy
    from rclpy.context import Context

    use_halfcar_dds_profile()
    context = Context()
    previous = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    try:
        rclpy.init(args=list(args), context=context, domain_id=domain_id)
    finally:
        if previous is None:
            os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
        else:
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = previous
    return context
