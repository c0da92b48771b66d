"""The DDS set-up every halfcar_ros process applies before ``rclpy.init``.

Fast DDS reads its XML profiles once per process, when its participant factory is first used
(at ``rclpy.init``), from the file named by ``FASTRTPS_DEFAULT_PROFILES_FILE`` (Fast DDS 2.x, the
one of ROS 2 Jazzy; ``FASTDDS_DEFAULT_PROFILES_FILE`` in 3.x).  :func:`use_halfcar_dds_profile`
points that variable at :data:`PROFILES_FILE` (a 50 ms writer heartbeat; the file says why) unless
the user has set either variable, in which case the user's file wins and nothing is changed.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

#: The profile shipped with the package (installed next to this module).
PROFILES_FILE = Path(__file__).with_name("fastdds_profiles.xml")
#: The variables Fast DDS 2.x and 3.x read the default profiles file from.
PROFILES_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def use_halfcar_dds_profile(env: MutableMapping[str, str] | None = None) -> str:
    """Point Fast DDS at :data:`PROFILES_FILE` unless a profiles file is already configured.

    Returns the profiles file in effect (the user's, or ours), for the node's start-up report.
    ``env`` defaults to ``os.environ``; call this before ``rclpy.init`` in the process.
    """
    target = os.environ if env is None else env
    for name in PROFILES_ENV:
        if target.get(name):
            return target[name]
    target[PROFILES_ENV[0]] = str(PROFILES_FILE)
    return str(PROFILES_FILE)
