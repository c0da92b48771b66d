"""``run_graph --two-hosts``: the graph's processes placed on the two ends of an emulated link.

The rig (plant_simulator, road_profile, power_monitor, the recorder) in one network namespace,
the controller in the other (:data:`PLACEMENT`), joined by a veth pair
(:class:`~halfcar_ros.graph.netns.Link`).  Every node is started with :meth:`Link.command` and
the two-host environment of :mod:`halfcar_ros.graph.dds_env` (Fast DDS over UDPv4 only, the run's
``ROS_DOMAIN_ID``, subnet discovery or static peers), so every message between the ECU and the
rig crosses the link.  Links left by killed runs are removed before the link is made; the link
is removed at the end of the run, and by its guardian process if run_graph itself dies.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from halfcar_ros.graph.dds_env import DISCOVERY_RANGE, link_env
from halfcar_ros.graph.netns import ADDRESSES, SIDES, SUBNET, Link, remove_stale
from halfcar_ros.graph.plan import RIG_CONTAINER

#: Which namespace each node of the graph runs in.
PLACEMENT: dict[str, str] = {
    "plant_simulator": "rig",
    "road_profile": "rig",
    "power_monitor": "rig",
    "recorder": "rig",
    "controller": "ecu",
}
#: Why each discovery choice (summary.json; doc/two-hosts.md has the measurements).
DISCOVERY_WHY = {
    "subnet": "multicast discovery on the link's subnet: needs no address and costs the least traffic on a link "
    "whose bandwidth is under test",
    "static": "multicast discovery and ROS_STATIC_PEERS = the other host's address: for a network that does not "
    "carry multicast",
}


class TwoHosts:
    """The link of one run and where its processes go; made by :meth:`open`, removed by :meth:`close`."""

    def __init__(self, link: Link, discovery: str, domain_id: int, stale_removed: list[str]) -> None:
        self.link = link
        self.discovery = discovery
        self.domain_id = domain_id
        self.stale_removed = stale_removed

    @classmethod
    def open(cls, discovery: str, domain_id: int) -> TwoHosts:
        """Remove the links of dead runs, then make this run's (LinkError, one line, if a step fails)."""
        stale = remove_stale()
        return cls(Link.create(), discovery, domain_id, stale)

    def side(self, name: str) -> str:
        """The namespace of process ``name`` (``--composed``: the rig's nodes are one process)."""
        return "rig" if name == RIG_CONTAINER else PLACEMENT[name]

    def command(self, name: str, argv: list[str]) -> list[str]:
        """``argv`` of process ``name``, run inside its namespace."""
        return self.link.command(self.side(name), argv)

    def env(self, name: str, base: Mapping[str, str]) -> dict[str, str]:
        """``base`` with the two-host DDS environment of process ``name``'s side."""
        return link_env(base, self.link, self.side(name), self.domain_id, self.discovery)

    def close(self) -> list[str]:
        """Remove the link (ends anything still inside); the names deleted."""
        return self.link.remove()

    def describe(self) -> dict[str, Any]:
        """summary.json's ``two_hosts``: the namespaces, addresses, placement and discovery."""
        return {
            "namespaces": dict(self.link.names),
            "subnet": SUBNET,
            "addresses": dict(ADDRESSES),
            "placement": {side: sorted(n for n, s in PLACEMENT.items() if s == side) for side in SIDES},
            "transport": "UDPv4 only (no shared memory)",
            "discovery": {
                "choice": self.discovery,
                "ros_automatic_discovery_range": DISCOVERY_RANGE,
                "static_peers": {s: self.link.peer_address(s) for s in SIDES} if self.discovery == "static" else None,
                "why": DISCOVERY_WHY[self.discovery],
            },
            "stale_links_removed": self.stale_removed,
        }
