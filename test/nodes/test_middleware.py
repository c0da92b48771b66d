"""The DDS profile every halfcar_ros process applies before ``rclpy.init`` (middleware.py).

Its effect on a run (the final acknowledgement wait: ~10 ms instead of 0.3-3 s) is asserted on
real runs in test/cli/test_run_graph.py (``ack_wait_s``).
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from halfcar_ros.nodes.middleware import PROFILES_ENV, PROFILES_FILE, use_halfcar_dds_profile

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_the_profile_is_used_when_none_is_configured() -> None:
    env: dict[str, str] = {"ROS_DOMAIN_ID": "7"}
    assert use_halfcar_dds_profile(env) == str(PROFILES_FILE)
    assert env == {"ROS_DOMAIN_ID": "7", "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILES_FILE)}


@pytest.mark.parametrize("variable", PROFILES_ENV)
def test_a_users_profiles_file_wins(variable: str) -> None:
    env = {variable: "/home/me/my_profiles.xml"}
    assert use_halfcar_dds_profile(env) == "/home/me/my_profiles.xml"
    assert env == {variable: "/home/me/my_profiles.xml"}


def test_the_profile_sets_a_50_ms_writer_heartbeat_as_the_default_writer_profile() -> None:
    root = ET.parse(PROFILES_FILE).getroot()
    writers = root.findall("p:data_writer", NS)
    assert len(writers) == 1 and writers[0].get("is_default_profile") == "true"
    period = writers[0].find("p:times/p:heartbeatPeriod", NS)
    assert period is not None
    assert (period.findtext("p:sec", namespaces=NS), period.findtext("p:nanosec", namespaces=NS)) == ("0", "50000000")
    assert len(list(root)) == 1  # nothing else: every other Fast DDS default stays as it is


def test_the_profile_is_installed_with_the_package() -> None:
    from ament_index_python.packages import get_package_prefix

    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    installed = Path(get_package_prefix("halfcar_ros")) / "lib" / version / "site-packages" / "halfcar_ros" / "nodes"
    assert (installed / PROFILES_FILE.name).read_bytes() == PROFILES_FILE.read_bytes()
