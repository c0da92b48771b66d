"""The graph's nodes by name, without rclpy: which nodes make the graph, which are the rig's, the recorder.

``run_graph`` starts them by these names (``graph/plan.py``), and the containers run the node
classes of these names (``nodes/graph_container.py``).
"""

from __future__ import annotations

CONTROLLER = "controller"
PLANT = "plant_simulator"
#: The graph's nodes in start order: the plant last, as it waits for its readers.
GRAPH_NODES: tuple[str, ...] = ("power_monitor", CONTROLLER, "road_profile", PLANT)
#: The rig's nodes: all but the controller (the one under test, on another host or a user's own).
RIG_NODES: tuple[str, ...] = tuple(n for n in GRAPH_NODES if n != CONTROLLER)
#: The recorder: started beside the graph when a run records, not one of its nodes.
RECORDER = "recorder"
