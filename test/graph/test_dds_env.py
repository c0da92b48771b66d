"""The two-host DDS environment (halfcar_ros/graph/dds_env.py) and the UDP-only profile it names."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from halfcar_ros.graph.dds_env import DISCOVERY_CHOICES, UDP_PROFILES_FILE, two_host_env
from halfcar_ros.nodes.middleware import (
    PROFILES_ENV,
    PROFILES_FILE,
    QOS_FROM_XML_ENV,
    profile_limit_warning,
    use_halfcar_dds_profile,
)

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _canonical(element: ET.Element) -> str:
    return ET.canonicalize(ET.tostring(element, encoding="unicode"), strip_text=True)


def _duration_ns(element: ET.Element | None) -> int:
    assert element is not None
    seconds, nanoseconds = (element.findtext(f"p:{part}", namespaces=NS) or "0" for part in ("sec", "nanosec"))
    return int(seconds) * 10**9 + int(nanoseconds)


def _nack_suppression_ns(times: ET.Element) -> int:
    element = times.find("p:nackSupressionDuration", NS)
    assert element is not None
    times.remove(element)
    return _duration_ns(element)


def test_the_udp_profile_has_the_writer_and_reader_profiles_of_the_shared_memory_one() -> None:
    """The same histories and heartbeat; only the NACK suppression differs: over a UDP link, which loses
    samples, it is a tenth of the heartbeat or less, so a repair waits for the heartbeat, not for it."""
    udp, local = ET.parse(UDP_PROFILES_FILE).getroot(), ET.parse(PROFILES_FILE).getroot()
    (local_times,) = local.iter(f"{{{NS['p']}}}times")
    (udp_times,) = udp.iter(f"{{{NS['p']}}}times")
    heartbeat_ns = _duration_ns(udp_times.find("p:heartbeatPeriod", NS))
    udp_ns, local_ns = _nack_suppression_ns(udp_times), _nack_suppression_ns(local_times)
    assert 0 < udp_ns <= heartbeat_ns // 10 and udp_ns < local_ns
    for kind in ("data_writer", "data_reader"):
        expected = [_canonical(e) for e in local.findall(f"p:{kind}", NS)]
        assert [_canonical(e) for e in udp.findall(f"p:{kind}", NS)] == expected and expected
    assert profile_limit_warning(str(UDP_PROFILES_FILE), 100000) is None  # the nodes see no short histories


def test_the_udp_profile_turns_the_builtin_transports_off_and_keeps_one_udpv4_transport() -> None:
    root = ET.parse(UDP_PROFILES_FILE).getroot()
    participants = root.findall("p:participant", NS)
    assert len(participants) == 1 and participants[0].get("is_default_profile") == "true"
    assert participants[0].findtext("p:rtps/p:useBuiltinTransports", namespaces=NS) == "false"
    used = [e.text for e in participants[0].findall("p:rtps/p:userTransports/p:transport_id", NS)]
    descriptors = root.findall("p:transport_descriptors/p:transport_descriptor", NS)
    assert [d.findtext("p:transport_id", namespaces=NS) for d in descriptors] == used and len(used) == 1
    assert descriptors[0].findtext("p:type", namespaces=NS) == "UDPv4"
    assert descriptors[0].findtext("p:maxMessageSize", namespaces=NS) == "1472"  # one Ethernet frame
    (local,) = ET.parse(PROFILES_FILE).getroot().findall("p:participant/p:rtps/p:builtin", NS)
    (builtin,) = participants[0].findall("p:rtps/p:builtin", NS)
    assert _canonical(builtin) == _canonical(local)  # the same discovery histories


@pytest.mark.parametrize("discovery", DISCOVERY_CHOICES)
def test_the_environment_names_the_udp_profile_the_domain_and_the_discovery(discovery: str) -> None:
    base = {"PATH": "/usr/bin", "ROS_LOCALHOST_ONLY": "1", "FASTRTPS_DEFAULT_PROFILES_FILE": "/home/me/shm.xml",
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "192.0.2.7"}  # fmt: skip
    env = two_host_env(base, 42, "10.231.15.2", discovery)
    assert env["PATH"] == "/usr/bin" and "ROS_LOCALHOST_ONLY" not in env
    assert {name: env[name] for name in PROFILES_ENV} == {name: str(UDP_PROFILES_FILE) for name in PROFILES_ENV}
    assert env[QOS_FROM_XML_ENV] == "1"  # the profile's history memory policy applies
    assert use_halfcar_dds_profile(env) == str(UDP_PROFILES_FILE)  # a node keeps it
    assert env["ROS_DOMAIN_ID"] == "42" and env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"  # LOCALHOST would bring shared memory back
    assert env["ROS_STATIC_PEERS"] == ("10.231.15.2" if discovery == "static" else "")
    assert base["ROS_STATIC_PEERS"] == "192.0.2.7"  # the base is not changed


def test_the_installed_package_carries_the_udp_profile() -> None:
    assert UDP_PROFILES_FILE.is_file() and UDP_PROFILES_FILE.parent == PROFILES_FILE.parent


@pytest.mark.parametrize(("domain", "discovery"), [(233, "subnet"), (-1, "subnet"), (0, "multicast")])
def test_bad_input_is_refused(domain: int, discovery: str) -> None:
    with pytest.raises(ValueError, match="allowed"):
        two_host_env({}, domain, "10.231.15.2", discovery)
