"""The emulated two-host link (halfcar_ros/graph/netns.py) with real namespaces, a real veth pair,
real nftables and tc rules, and real rclpy processes on the UDP-only profile on both sides."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from halfcar_ros.graph import link_faults
from halfcar_ros.graph.netns import VETH, Link, list_namespaces, remove_stale

HERE = Path(__file__).resolve().parent
#: The conftest's ``start_peer`` and the Peer it returns (send, expect, drain, close, popen).
StartPeer = Callable[..., Any]
Peer = Any


def _pub_and_sub(start_peer: StartPeer, discovery: str = "subnet") -> tuple[Peer, Peer]:
    sub = start_peer("ecu", "link_peer.py", "sub", discovery=discovery)
    sub.expect("ready")
    pub = start_peer("rig", "link_peer.py", "pub", discovery=discovery)
    pub.expect("matched")
    return pub, sub


def _received(sub: Peer, count: int, timeout: float = 60.0) -> list[int]:
    return [int(sub.expect("got", timeout).split()[1]) for _ in range(count)]


@pytest.mark.parametrize("discovery", ["subnet", "static"])
def test_messages_cross_the_veth_from_rig_to_ecu_over_udp_only(
    link: Link, start_peer: StartPeer, discovery: str
) -> None:
    pub, sub = _pub_and_sub(start_peer, discovery)
    before = link.counters()
    pub.send("publish 200")
    assert _received(sub, 200) == list(range(200))
    pub.send("acked")
    assert pub.expect("acked") == "acked True"
    after = link.counters()
    assert after.ecu.udp_in_packets - before.ecu.udp_in_packets >= 200  # one datagram per message at least
    assert after.rig.udp_in_packets > before.rig.udp_in_packets  # the acknowledgements came back
    sub.close()
    assert sub.expect("shm_mapped") == "shm_mapped False"


def test_a_partition_drops_everything_and_reliable_qos_delivers_once_it_ends(link: Link, start_peer: StartPeer) -> None:
    pub, sub = _pub_and_sub(start_peer)
    link.partition(True)
    before = link.counters()
    pub.send("publish 50")
    pub.expect("published 50")
    assert not [line for line in sub.drain(2.0) if line.startswith("got")]
    during = link.counters()
    assert during.ecu.partition_dropped_packets - before.ecu.partition_dropped_packets >= 50
    assert during.ecu.loss_dropped_packets == during.rig.loss_dropped_packets == 0
    link.partition(False)
    ended = link.counters()
    assert _received(sub, 50) == list(range(50))  # the writer kept them and repaired the gap
    after = link.counters()
    assert after.ecu.partition_dropped_packets == ended.ecu.partition_dropped_packets  # the rule is gone
    assert after.rig.partition_dropped_packets == ended.rig.partition_dropped_packets
    assert after.as_dict()["partition_dropped_packets"] >= 50


def test_with_5_percent_loss_every_message_arrives_in_order_and_the_drops_are_counted(
    link: Link, start_peer: StartPeer
) -> None:
    link.loss(5)  # from the start: discovery runs over the lossy link too
    pub, sub = _pub_and_sub(start_peer)
    pub.send("publish 400")
    assert _received(sub, 400) == list(range(400))
    pub.send("acked")
    assert pub.expect("acked") == "acked True"
    counters = link.counters()
    assert counters.ecu.loss_dropped_packets > 0  # P(no drop in >= 400 packets) = 0.95 ** 400 < 1e-8
    assert counters.as_dict()["loss_dropped_packets"] == counters.ecu.loss_dropped_packets + (
        counters.rig.loss_dropped_packets
    )


def _udp(link: Link, start_peer: StartPeer, sender: str, count: int, size: int, port: int) -> tuple[int, int, float]:
    """``count`` datagrams of ``size`` bytes from ``sender`` to the other end: (received, bytes, seconds)."""
    receiver = "ecu" if sender == "rig" else "rig"
    recv = start_peer(receiver, "udp_peer.py", "recv", link.address(receiver), str(port), discovery=None)
    recv.expect("ready", 30)
    started = time.monotonic()
    link.run(sender, [sys.executable, str(HERE / "udp_peer.py"), "send", link.address(receiver), str(port),
                      str(count), str(size)])  # fmt: skip
    _, got, total = recv.expect("received", 120).split()
    elapsed = time.monotonic() - started
    recv.popen.wait(timeout=10)
    return int(got), int(total), elapsed


def test_loss_drops_that_share_of_the_udp_packets_both_ways(link: Link, start_peer: StartPeer) -> None:
    link.loss(30)
    for sender, receiver_side in (("rig", "ecu"), ("ecu", "rig")):
        before = getattr(link.counters(), receiver_side)
        got, _, _ = _udp(link, start_peer, sender, 2000, 64, 9000)
        after = getattr(link.counters(), receiver_side)
        arrived = after.udp_in_packets - before.udp_in_packets
        dropped = after.loss_dropped_packets - before.loss_dropped_packets
        assert arrived > 1000
        assert got == arrived - dropped  # what the rule did not drop reached the socket
        assert abs(dropped - 0.3 * arrived) <= 6 * math.sqrt(arrived * 0.3 * 0.7)  # binomial, p = 0.3


def test_rate_puts_tbf_on_both_ends_and_bounds_what_passes(link: Link, start_peer: StartPeer) -> None:
    link.rate("1mbit")
    for side in ("rig", "ecu"):
        shown = json.loads(link.run(side, ["tc", "-j", "qdisc", "show", "dev", VETH[side]]).stdout)
        assert [q["kind"] for q in shown if q.get("root")] == ["tbf"]
        assert [q["options"]["rate"] for q in shown if q.get("root")] == [125_000]  # bytes/s
    before = link.counters().rig.qdisc
    got, total, elapsed = _udp(link, start_peer, "rig", 2000, 1000, 9001)  # 2 MB offered at once
    after = link.counters().rig.qdisc
    assert before is not None and after is not None
    assert after.sent_bytes - before.sent_bytes >= total > 0  # the qdisc's counters moved with the traffic
    assert after.dropped_packets > before.dropped_packets  # the offer exceeded the rate: tbf dropped
    burst = max(link_faults.TBF_MIN_BURST_BYTES, 1_000_000 / 8 * 0.010)
    queue = 1_000_000 / 8 * link_faults.TBF_LATENCY_MS / 1000
    assert total <= burst + queue + 1_000_000 / 8 * elapsed + 1514  # the token bucket's bound
    assert got < 2000
    link.rate(None)
    assert link.counters().rig.qdisc is None and link.counters().ecu.qdisc is None


@pytest.mark.parametrize("text", ["2mbit", "1.5mbit", "64kbps", "1mibit", "10gbit"])
def test_each_rate_accepted_is_installed_by_tc_at_that_value(link: Link, text: str) -> None:
    link.rate(text)
    shown = json.loads(link.run("rig", ["tc", "-j", "qdisc", "show", "dev", VETH["rig"]]).stdout)
    assert [q["options"]["rate"] * 8 for q in shown if q.get("root")] == [link_faults.parse_rate(text)]


def test_remove_leaves_no_namespace_interface_or_process_behind(link: Link) -> None:
    sleeper = subprocess.Popen(link.command("rig", ["sleep", "300"]))
    link.partition(True)
    link.rate("2mbit")
    names = set(link.names.values())
    assert names <= set(list_namespaces())
    assert sorted(link.remove()) == sorted(names)
    assert not names & set(list_namespaces())
    host_links = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True, check=True).stdout
    assert not [name for name in VETH.values() if name in host_links]
    assert sleeper.wait(timeout=10) == -signal.SIGTERM
    assert link.remove() == []  # twice is fine


_OWNER = """
import json, subprocess, sys, time
sys.path.insert(0, {root!r})
from halfcar_ros.graph.netns import Link
link = Link.create()
sleeper = subprocess.Popen(link.command("ecu", ["sleep", "300"]))
print(json.dumps({{"names": list(link.names.values()), "guardian": link.guardian_pid, "sleeper": sleeper.pid}}),
      flush=True)
time.sleep(300)
"""


def _owner() -> tuple[subprocess.Popen[str], dict[str, object]]:
    code = _OWNER.format(root=str(Path(__file__).resolve().parents[2]))
    owner = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert owner.stdout is not None
    return owner, json.loads(owner.stdout.readline())


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


@pytest.mark.usefixtures("netns")
def test_the_guardian_removes_the_namespaces_of_a_sigkilled_owner() -> None:
    owner, info = _owner()
    names = set(info["names"])  # type: ignore[arg-type]
    assert names <= set(list_namespaces())
    owner.kill()
    owner.wait()
    deadline = time.monotonic() + 30
    while names & set(list_namespaces()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not names & set(list_namespaces())
    assert _gone(int(info["sleeper"]))  # type: ignore[call-overload]
    while not _gone(int(info["guardian"])) and time.monotonic() < deadline:  # type: ignore[call-overload]
        time.sleep(0.1)
    assert _gone(int(info["guardian"]))  # type: ignore[call-overload]


def test_remove_stale_removes_a_dead_owners_pair_and_leaves_a_live_one(link: Link) -> None:
    owner, info = _owner()
    os.kill(int(info["guardian"]), signal.SIGKILL)  # type: ignore[call-overload]
    while not _gone(int(info["guardian"])):  # type: ignore[call-overload]
        time.sleep(0.02)
    owner.kill()
    owner.wait()
    stale = set(info["names"])  # type: ignore[arg-type]
    assert stale <= set(list_namespaces())  # no guardian left: only remove_stale can remove them
    removed = remove_stale()
    assert stale <= set(removed)
    assert not set(link.names.values()) & set(removed)
    assert not stale & set(list_namespaces())
    assert set(link.names.values()) <= set(list_namespaces())
    assert _gone(int(info["sleeper"]))  # type: ignore[call-overload]


def test_bad_fault_inputs_are_one_line_errors_and_change_nothing(link: Link) -> None:
    for bad in (-1, 100.5, float("nan"), "five"):
        with pytest.raises(link_faults.LinkInputError, match=r"^link loss .*: allowed: a percentage 0\.\.100"):
            link.loss(bad)  # type: ignore[arg-type]
    for text in ("2", "fast", "2 mbit", "0kbit", "500bit", "200gbit", "-1mbit"):
        with pytest.raises(link_faults.LinkInputError, match=r"^link rate .*: allowed: a number and a tc unit"):
            link.rate(text)
    rules = link.run("rig", ["nft", "list", "chain", "inet", link_faults.TABLE, "faults"]).stdout
    assert "drop" not in rules and link.counters().rig.qdisc is None


_REASON = """
import os, sys
sys.path.insert(0, {root!r})
from halfcar_ros.graph.netns import Link, LinkUnavailableError, unavailable_reason
if sys.argv[1] == "user":
    os.seteuid(65534)
try:
    Link.create()
except LinkUnavailableError as exc:
    print(exc)
"""


@pytest.mark.usefixtures("netns")
def test_where_namespaces_cannot_be_made_create_says_why_in_one_line(tmp_path: Path) -> None:
    code = _REASON.format(root=str(Path(__file__).resolve().parents[2]))
    user = subprocess.run([sys.executable, "-c", code, "user"], capture_output=True, text=True, timeout=60)
    assert user.stdout.strip().splitlines() == [
        "two-host link: creating network namespaces needs root (run as root, e.g. with sudo)"
    ]
    for tool in ("ip", "tc"):  # a PATH with ip and tc but no nft
        os.symlink(subprocess.run(["which", tool], capture_output=True, text=True).stdout.strip(), tmp_path / tool)
    env = {**os.environ, "PATH": str(tmp_path)}
    tools = subprocess.run([sys.executable, "-c", code, "tools"], capture_output=True, text=True, env=env, timeout=60)
    assert tools.stdout.strip().splitlines() == ["two-host link: nft not found (apt-get install nftables)"]
