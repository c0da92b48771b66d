"""Who published ``/halfcar/command`` during a recording: the node names the bag's ``custom_data`` keeps.

A run's controller is whoever commanded the plant.  The recorder asks the graph for the
publishers of ``/halfcar/command`` (``get_publishers_info_by_topic``) at each of its discovery
polls and once more at the end, and keeps every node it saw (name and namespace, in order of
appearance).  When the list grows it goes into the bag's ``custom_data``
(:data:`~halfcar_ros.bag.metadata.KEY_COMMAND_PUBLISHERS`), so that analysis can name a
controller that announced nothing (doc/external-controller.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # rclpy-free at import: run_graph's watch shares known()
    from rclpy.node import Node

from halfcar_ros.topics import COMMAND

#: The name rmw reports for an endpoint whose node it does not know yet (discovery still under way).
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def known(info: Any) -> bool:
    """Whether an endpoint's node is known yet (its name and namespace have been discovered)."""
    return str(info.node_name) != UNKNOWN_NODE and "_NODE_NAMESPACE_UNKNOWN_" not in str(info.node_namespace)


class PublisherLog:
    """Every node seen publishing ``topic`` (default ``/halfcar/command``); :meth:`poll` says if one is new."""

    def __init__(self, node: Node, topic: str = COMMAND.name) -> None:
        self.node = node
        self.topic = topic
        self.seen: list[dict[str, str]] = []

    def poll(self) -> bool:
        """Look at the topic's publishers now; True if one was not seen before."""
        grew = False
        for info in self.node.get_publishers_info_by_topic(self.topic):
            if not known(info):
                continue  # seen again at a later poll, once discovery has its name
            entry = {"node": str(info.node_name), "namespace": str(info.node_namespace or "/")}
            if entry not in self.seen:
                self.seen.append(entry)
                grew = True
        return grew
