"""middleware.py: the DDS profile every halfcar_ros process applies before ``rclpy.init``, and
the removal of dead processes' shared-memory segments (on a real run: test/cli/test_faults.py).

Its effect on a run (the final acknowledgement wait: ~10 ms instead of 0.3-3 s) is asserted on
real runs in test/cli/test_run_graph.py (``ack_wait_s``).
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from halfcar_ros.nodes.middleware import (
    PROFILES_ENV,
    PROFILES_FILE,
    QOS_FROM_XML_ENV,
    ShmCleanup,
    profile_env,
    profile_limit_warning,
    remove_zombie_segments,
    use_halfcar_dds_profile,
)

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_the_profile_is_used_when_none_is_configured() -> None:
    env: dict[str, str] = {"ROS_DOMAIN_ID": "7"}
    assert use_halfcar_dds_profile(env) == str(PROFILES_FILE)
    assert env == {"ROS_DOMAIN_ID": "7", **{name: str(PROFILES_FILE) for name in PROFILES_ENV}, QOS_FROM_XML_ENV: "1"}


@pytest.mark.parametrize("variable", PROFILES_ENV)
def test_a_users_profiles_file_wins(variable: str) -> None:
    env = {variable: "/home/me/my_profiles.xml"}
    assert use_halfcar_dds_profile(env) == "/home/me/my_profiles.xml"
    assert env == {variable: "/home/me/my_profiles.xml"}


def test_the_profile_sets_a_50_ms_heartbeat_and_lifts_the_5000_sample_limit() -> None:
    root = ET.parse(PROFILES_FILE).getroot()
    writers = root.findall("p:data_writer", NS)
    readers = root.findall("p:data_reader", NS)
    assert len(writers) == len(readers) == 1 and len(list(root)) == 3  # and the participant: every other default stays
    assert writers[0].get("is_default_profile") == readers[0].get("is_default_profile") == "true"
    period = writers[0].find("p:times/p:heartbeatPeriod", NS)
    assert period is not None
    assert (period.findtext("p:sec", namespaces=NS), period.findtext("p:nanosec", namespaces=NS)) == ("0", "50000000")
    for entity in (*writers, *readers):
        assert entity.findtext("p:topic/p:resourceLimitsQos/p:max_samples", namespaces=NS) == "100000"


def test_histories_grow_one_sample_at_a_time_and_the_rest_is_what_rmw_fastrtps_would_set() -> None:
    """DYNAMIC_REUSABLE: rmw_fastrtps's PREALLOCATED_WITH_REALLOC grows a history's pool by a tenth of
    its size at once, inside the publish (or the intra-process take) that finds it full: 1-2 ms late
    ticks from 11 s into a realtime run on (11.1, 12.3, 13.5, 14.9 s, ...).  With RMW_FASTRTPS_USE_QOS_FROM_XML the file
    also has to set what rmw would: synchronous publishing, no data sharing, reallocating discovery
    histories (discovery messages above 5000 bytes).  The UDP profile's are the same
    (test/graph/test_dds_env.py)."""
    root = ET.parse(PROFILES_FILE).getroot()
    (writer,) = root.findall("p:data_writer", NS)
    (reader,) = root.findall("p:data_reader", NS)
    for entity in (writer, reader):
        assert entity.findtext("p:historyMemoryPolicy", namespaces=NS) == "DYNAMIC_REUSABLE"
        assert entity.findtext("p:qos/p:data_sharing/p:kind", namespaces=NS) == "OFF"
    assert writer.findtext("p:qos/p:publishMode/p:kind", namespaces=NS) == "SYNCHRONOUS"
    (participant,) = root.findall("p:participant", NS)
    assert participant.get("is_default_profile") == "true"
    for history in ("readerHistoryMemoryPolicy", "writerHistoryMemoryPolicy"):
        assert participant.findtext(f"p:rtps/p:builtin/p:{history}", namespaces=NS) == "PREALLOCATED_WITH_REALLOC"
    assert profile_env("/p.xml") == {**{name: "/p.xml" for name in PROFILES_ENV}, QOS_FROM_XML_ENV: "1"}


def test_a_reader_that_falls_behind_keeps_the_newest_depth_samples() -> None:
    """KEEP_LAST as the QoS says: 12000 samples to a lockstep reader (depth 10000) that takes none
    keep samples 2000..11999.  Fast DDS's default max_samples (5000) kept 0..4999 instead.  In a
    fresh process: Fast DDS reads its profiles once per process."""
    script = """
import struct
import rclpy
from std_msgs.msg import Float64MultiArray
from halfcar_ros.nodes.qos import qos_for
from halfcar_ros.nodes.middleware import use_halfcar_dds_profile
use_halfcar_dds_profile()
context = rclpy.Context()
rclpy.init(context=context, domain_id=46)
node = rclpy.create_node("behind", context=context)
sub = node.create_subscription(Float64MultiArray, "/t", lambda _m: None, qos_for("lockstep"), raw=True)
pub = node.create_publisher(Float64MultiArray, "/t", qos_for("lockstep"))
message = Float64MultiArray()
for i in range(12000):
    message.data = [float(i)]
    pub.publish(message)
kept = []
while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
    kept.append(int(struct.unpack("<d", taken[0][-8:])[0]))
print(len(kept), kept[0], kept[-1])
"""
    env = {k: v for k, v in os.environ.items() if k not in PROFILES_ENV}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["10000", "2000", "11999"], result.stdout + result.stderr


def test_the_profile_is_installed_with_the_package() -> None:
    from ament_index_python.packages import get_package_prefix

    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    installed = Path(get_package_prefix("halfcar_ros")) / "lib" / version / "site-packages" / "halfcar_ros" / "nodes"
    assert (installed / PROFILES_FILE.name).read_bytes() == PROFILES_FILE.read_bytes()


def _segment(folder: Path, name: str, size: int, age_s: float) -> tuple[Path, Path]:
    """A segment file of ``size`` bytes and its lock file, ``age_s`` old (as Fast DDS leaves them)."""
    segment, lock = folder / f"fastrtps_{name}", folder / f"fastrtps_{name}_el"
    segment.write_bytes(b"\0" * size)
    lock.write_bytes(b"")
    stamp = time.time() - age_s
    os.utime(lock, (stamp, stamp))
    return segment, lock


def test_zombie_segments_are_removed_and_live_or_young_ones_kept(tmp_path: Path) -> None:
    dead = _segment(tmp_path, "00ef6808e4385027", 1000, age_s=60)
    live = _segment(tmp_path, "3c43b5e9ec04749c", 2000, age_s=60)
    young = _segment(tmp_path, "ad2a0107fb80ccd5", 3000, age_s=0)  # its process may lock it next
    others = [tmp_path / name for name in ("fastrtps_port7411", "fastrtps_port7411_el", "sem.fastrtps_port7411_mutex")]
    for path in others:
        path.write_bytes(b"x")
        os.utime(path, (time.time() - 60, time.time() - 60))
    with live[1].open("ab") as holder:  # a live process holds its lock for its whole life
        fcntl.flock(holder, fcntl.LOCK_EX | fcntl.LOCK_NB)
        report = remove_zombie_segments(tmp_path)
    assert report == ShmCleanup(removed=1, freed_bytes=1000, in_use=2)
    assert not dead[0].exists() and not dead[1].exists()
    assert all(path.exists() for path in (*live, *young, *others))  # ports are shared and reused: kept


def test_a_missing_shm_folder_is_nothing_to_clean(tmp_path: Path) -> None:
    assert remove_zombie_segments(tmp_path / "absent") == ShmCleanup(0, 0, 0)


def _profiles(folder: Path, writer_max: str | None, reader_max: str | None, tag: str = "data_writer") -> str:
    def entity(kind: str, value: str | None) -> str:
        limits = f"<topic><resourceLimitsQos><max_samples>{value}</max_samples></resourceLimitsQos></topic>"
        return f'<{kind} profile_name="mine_{kind}" is_default_profile="true">{limits if value else ""}</{kind}>'

    path = folder / "mine.xml"
    path.write_text(
        f'<profiles xmlns="{NS["p"]}">{entity(tag, writer_max)}{entity("data_reader", reader_max)}</profiles>'
    )
    return str(path)


def test_a_users_profiles_file_that_keeps_the_5000_sample_cap_is_named_in_one_line(tmp_path: Path) -> None:
    text = profile_limit_warning(_profiles(tmp_path, None, "20000"), 10000)
    assert text is not None and "\n" not in text
    assert text.startswith(f"FASTRTPS_DEFAULT_PROFILES_FILE {tmp_path / 'mine.xml'}: the default data_writer")
    assert "allows 5000 samples per history (max_samples not set: Fast DDS default)" in text
    low = profile_limit_warning(_profiles(tmp_path, "20000", "6000"), 10000)
    assert low is not None and "data_reader profile allows 6000 samples" in low
    assert profile_limit_warning(_profiles(tmp_path, "20000", "10000", tag="publisher"), 10000) is None
    assert profile_limit_warning(str(PROFILES_FILE), 10000) is None
    broken = tmp_path / "broken.xml"
    broken.write_text("<profiles>")
    assert "not readable as XML" in (profile_limit_warning(str(broken), 10000) or "")


def test_a_node_started_with_such_a_file_says_so_at_start(tmp_path: Path) -> None:
    import signal

    from halfcar_ros.graph.processes import package_lib_dir

    config = Path(__file__).resolve().parents[2] / "config" / "halfcar.yaml"
    env = {k: v for k, v in os.environ.items() if k not in PROFILES_ENV}
    env.update(
        FASTRTPS_DEFAULT_PROFILES_FILE=_profiles(tmp_path, None, None),
        ROS_DOMAIN_ID="48",
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
    )
    proc = subprocess.Popen(
        [str(package_lib_dir() / "power_monitor"), "--ros-args", "--params-file", str(config)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    lines = [proc.stdout.readline(), proc.stdout.readline()]  # the start-up line, then the warning
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert "[WARN]" in lines[1] and "allows 5000 samples per history" in lines[1], lines
