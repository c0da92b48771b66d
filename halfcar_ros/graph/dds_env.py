"""The environment of a halfcar_ros process on one of two hosts (or in one namespace of a :class:`Link`).

Fast DDS over UDPv4 only (:data:`UDP_PROFILES_FILE`: no shared memory, so every message between
the hosts crosses the link), the run's ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``,
with one of two ways to find the other host:

* ``subnet`` (the default): Fast DDS's multicast discovery (239.255.0.1, TTL 1) alone: nothing to
  configure, one announcement per participant every 3 s.  It needs a network that carries
  multicast between the hosts (a cable or a switch does), and it reaches every participant of
  the domain on the subnet (the domain id keeps runs apart);
* ``static``: the same, and ``ROS_STATIC_PEERS`` = the other host's address, so each participant
  also announces itself to the peer by unicast (its first 4 participant ports): for a network
  that does not carry multicast.

Never ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the usual partner of ``ROS_STATIC_PEERS``):
with it rmw_fastrtps (Jazzy) replaces the profile's transports with shared memory and a UDPv4
transport of its own, so two processes in two namespaces of one machine would talk through
/dev/shm past the link, and every announcement goes to 32 ports of the peer twice.
doc/two-hosts.md has the measurements.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from halfcar_ros.graph.netns import Link
from halfcar_ros.nodes.middleware import profile_env

#: The UDPv4-only profile (its writer and reader profiles are those of fastdds_profiles.xml).
UDP_PROFILES_FILE = Path(__file__).resolve().parents[1] / "nodes" / "fastdds_profiles_udp.xml"
DISCOVERY_CHOICES = ("subnet", "static")
DEFAULT_DISCOVERY = "subnet"
#: ROS_AUTOMATIC_DISCOVERY_RANGE of either choice (see the module's docstring for why never LOCALHOST).
DISCOVERY_RANGE = "SUBNET"
#: Variables that would change the discovery set here (ROS_LOCALHOST_ONLY is Jazzy's deprecated form).
_CLEARED = ("ROS_LOCALHOST_ONLY", "ROS_DISCOVERY_SERVER")


def two_host_env(
    base: Mapping[str, str], domain_id: int, peer_address: str, discovery: str = DEFAULT_DISCOVERY
) -> dict[str, str]:
    """``base`` with the variables of a process on one of two hosts whose other host is ``peer_address``.

    Every profiles-file variable Fast DDS reads names the UDP profile (a user's file is replaced:
    it could turn shared memory back on).
    """
    if discovery not in DISCOVERY_CHOICES:
        raise ValueError(f"discovery {discovery!r}: allowed: {', '.join(DISCOVERY_CHOICES)}")
    if not 0 <= domain_id <= 232:
        raise ValueError(f"ROS_DOMAIN_ID {domain_id}: allowed: an integer 0..232")
    env = {key: value for key, value in base.items() if key not in _CLEARED}
    env.update(profile_env(UDP_PROFILES_FILE))
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = DISCOVERY_RANGE
    env["ROS_STATIC_PEERS"] = peer_address if discovery == "static" else ""
    return env


def link_env(
    base: Mapping[str, str], link: Link, side: str, domain_id: int, discovery: str = DEFAULT_DISCOVERY
) -> dict[str, str]:
    """:func:`two_host_env` for a process in ``side``'s namespace of ``link``."""
    return two_host_env(base, domain_id, link.peer_address(side), discovery)
