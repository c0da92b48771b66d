"""graph_container and rig_container: the graph's nodes of one host as one process on one loop.

``ros2 run halfcar_ros graph_container --ros-args --params-file config/halfcar.yaml``: road_profile,
plant_simulator, controller and power_monitor.  ``ros2 run halfcar_ros rig_container ...``: the
rig's three (road_profile, plant_simulator, power_monitor), for a controller in a process of its
own, on another host (``--two-hosts``) or a user's (``--controller external``).

The composed form of the graph (:mod:`halfcar_ros.nodes.composed`, in the spirit of a ROS 2
component container): each node is still its own rclpy node, with its name, its parameters (a
params file's node sections and ``-p node:name:=value`` apply as to the separate executables),
its topics, its summary and its events; their messages to each other stay inside the process.
The recorder, a user's observers and an external controller stay separate processes.  In
realtime the process runs at the plant's SCHED_FIFO priority.  ``run_graph --composed`` starts
the one that fits the run.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from halfcar_ros.nodes import names
from halfcar_ros.nodes.controller import ControllerNode
from halfcar_ros.nodes.plant_simulator import PlantSimulatorNode
from halfcar_ros.nodes.power_monitor import PowerMonitorNode
from halfcar_ros.nodes.road_profile import RoadProfileNode
from halfcar_ros.nodes.runner import run_nodes

#: The graph's nodes (:data:`names.GRAPH_NODES`), in the order they are created: the plant last.
NODES = {cls.NODE_NAME: cls for cls in (RoadProfileNode, PowerMonitorNode, ControllerNode, PlantSimulatorNode)}
#: rig_container's nodes (:data:`names.RIG_NODES`), in the same order.
RIG_NODES = {name: factory for name, factory in NODES.items() if name in names.RIG_NODES}


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_nodes("graph_container", NODES, argv, __doc__ or ""))


def rig_main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_nodes("rig_container", RIG_NODES, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
