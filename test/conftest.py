"""The whole test session runs on halfcar_ros's DDS profile, as every node process does.

Fast DDS reads its XML profiles once per process, at the first ``rclpy.init``: the tests that
start nodes in this process (the in-process graph, the recorder, observers) would otherwise get
Fast DDS's defaults, e.g. histories capped at 5000 samples (see halfcar_ros/nodes/middleware.py).
Processes the tests start inherit the variable; the nodes would set it themselves anyway.
"""

from halfcar_ros.nodes.middleware import use_halfcar_dds_profile

use_halfcar_dds_profile()
