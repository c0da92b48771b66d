"""An emulated two-host link: network namespaces ``rig`` and ``ecu`` joined by a veth pair.

:meth:`Link.create` makes both namespaces (names unique per run: ``halfcar-<owner pid>-<owner start
time>-<token>-<side>``, so a pair left by a killed run is recognised by its dead owner), creates
the veth pair directly inside them (no interface ever appears in the host's namespace), gives the
ends :data:`ADDRESSES` in the /30 :data:`SUBNET`, which exists only inside these namespaces, and
sets loopback up.  No multicast route is added: Fast DDS sends its multicast discovery through each
interface it picks (``IP_MULTICAST_IF``), which needs no route (doc/two-hosts.md).

:meth:`Link.command` is how a process is started inside one namespace; :meth:`Link.loss`,
:meth:`Link.partition` and :meth:`Link.rate` inject the link's faults with rules that live inside
the namespaces only (:mod:`halfcar_ros.graph.link_faults`); :meth:`Link.counters` reads what they
dropped.  :meth:`Link.remove` removes everything (ending any process still inside), and a guardian
process does the same when the owner dies, even by SIGKILL.  :func:`remove_stale` removes the
pairs of dead owners (call it before each run, like ``remove_zombie_segments`` for /dev/shm).
Needs root, ``ip``, ``tc`` and ``nft``; :func:`unavailable_reason` says in one line what is missing.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from halfcar_ros.graph import link_faults
from halfcar_ros.graph.link_faults import SideCounters

SIDES = ("rig", "ecu")
#: The link's /30 and each end's address and interface (the same in every pair: each pair is private).
SUBNET = "10.231.15.0/30"
ADDRESSES = {"rig": "10.231.15.1", "ecu": "10.231.15.2"}
VETH = {"rig": "hc-rig", "ecu": "hc-ecu"}
NAME_PREFIX = "halfcar"
NAME_PATTERN = re.compile(
    rf"^{NAME_PREFIX}-(?P<pid>[0-9]+)-(?P<start>[0-9]+)-(?P<token>[0-9a-f]{{8}})-(?P<side>rig|ecu)$"
)
#: How long the processes still inside a namespace get between SIGTERM and SIGKILL on removal [s].
REMOVE_GRACE_S = 3.0
#: How long :meth:`Link.create` waits for the veth ends to be operational [s].
LINK_UP_TIMEOUT_S = 10.0
_COMMAND_TIMEOUT_S = 30.0


class LinkError(RuntimeError):
    """A command that builds, changes or reads the link failed (one line: the command and its error)."""


class LinkUnavailableError(LinkError):
    """Network namespaces cannot be made here (one line: why)."""


def unavailable_reason() -> str | None:
    """Why network namespaces cannot be made here, in one line; None when they can."""
    if not sys.platform.startswith("linux"):
        return f"two-host link: network namespaces need Linux (this is {sys.platform})"
    if os.geteuid() != 0:
        return "two-host link: creating network namespaces needs root (run as root, e.g. with sudo)"
    missing = [tool for tool in ("ip", "tc", "nft") if shutil.which(tool) is None]
    if missing:
        packages = sorted({"nftables" if tool == "nft" else "iproute2" for tool in missing})
        return f"two-host link: {', '.join(missing)} not found (apt-get install {' '.join(packages)})"
    return None


def _run(argv: Sequence[str], stdin: str | None = None, check: bool = True) -> subprocess.CompletedProcess[str]:
    try:
        result = subprocess.run(list(argv), input=stdin, capture_output=True, text=True, timeout=_COMMAND_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise LinkError(f"two-host link: {' '.join(argv)}: {exc}") from None
    if check and result.returncode != 0:
        error = (result.stderr.strip() or result.stdout.strip() or f"exit code {result.returncode}").splitlines()[-1]
        raise LinkError(f"two-host link: {' '.join(argv)}: {error}")
    return result


def _start_time(pid: int) -> int | None:
    """The process's start time (clock ticks after boot, /proc/PID/stat field 22); None if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[19])


def list_namespaces() -> list[str]:
    """The names ``ip netns list`` shows (all of them, ours or not)."""
    out = _run(["ip", "netns", "list"]).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def namespace_pids(name: str) -> list[int]:
    """The processes inside namespace ``name`` (none when it does not exist)."""
    result = _run(["ip", "netns", "pids", name], check=False)
    return [int(word) for word in result.stdout.split() if word.isdigit()] if result.returncode == 0 else []


def teardown(names: Sequence[str], grace_s: float = REMOVE_GRACE_S) -> list[str]:
    """End every process inside the namespaces (SIGTERM, SIGKILL after ``grace_s``), delete them.

    Deleting a namespace destroys its veth end and so the pair.  Returns the names deleted.
    Idempotent: a name that does not exist is skipped.  LinkError if a namespace is still listed
    or a process inside did not end (the namespace then lives on, unnamed, until it does).
    """
    present = set(list_namespaces())
    names = [name for name in names if name in present]
    pids = {pid for name in names for pid in namespace_pids(name) if pid != os.getpid()}
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, sig)
        deadline = time.monotonic() + (grace_s if sig == signal.SIGTERM else 5.0)
        while pids and time.monotonic() < deadline:
            pids = {pid for pid in pids if _alive(pid)}
            time.sleep(0.02)
        if not pids:
            break
    errors = [_run(["ip", "netns", "delete", name], check=False) for name in names]
    left = set(names) & set(list_namespaces())
    if left:
        detail = "; ".join(e.stderr.strip() for e in errors if e.returncode != 0) or "still listed"
        raise LinkError(f"two-host link: could not delete {', '.join(sorted(left))}: {detail}")
    if pids:
        raise LinkError(f"two-host link: processes {sorted(pids)} inside {', '.join(names)} did not end")
    return names


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a running process; a zombie counts as gone (and is left to its parent to
    reap: a launcher's ``Popen`` must still see how its child ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def remove_stale() -> list[str]:
    """Remove the pairs whose owner process has died (its pid is gone or is another process now).

    Returns the names removed.  A live owner's pair is left alone, whoever owns it.
    """
    stale = []
    for name in list_namespaces():
        match = NAME_PATTERN.match(name)
        if match and _start_time(int(match["pid"])) != int(match["start"]):
            stale.append(name)
    return teardown(stale, grace_s=0.0) if stale else []


@dataclass(frozen=True)
class LinkCounters:
    """What the rules of both namespaces counted (``rig``: packets that came in from the ECU, and so on)."""

    rig: SideCounters
    ecu: SideCounters

    def as_dict(self) -> dict[str, object]:
        sides = (self.rig, self.ecu)
        return {
            "rig": self.rig.as_dict(),
            "ecu": self.ecu.as_dict(),
            "loss_dropped_packets": sum(s.loss_dropped_packets for s in sides),
            "partition_dropped_packets": sum(s.partition_dropped_packets for s in sides),
            "rate_dropped_packets": sum(s.qdisc.dropped_packets for s in sides if s.qdisc is not None),
        }


class Link:
    """Two namespaces joined by a veth pair, with their faults; made by :meth:`create`."""

    def __init__(self, names: dict[str, str], guardian: subprocess.Popen[bytes], guard_fd: int) -> None:
        self.names = names
        self._guardian = guardian
        self._guard_fd = guard_fd
        self._loss_pct = 0.0
        self._partitioned = False
        self.rate_bps: int | None = None
        self.removed = False

    @classmethod
    def create(cls) -> Link:
        """Make the pair (guardian first, so even a kill half-way leaves nothing); LinkUnavailableError
        with one line where namespaces cannot be made, LinkError when a step fails (nothing is left)."""
        reason = unavailable_reason()
        if reason is not None:
            raise LinkUnavailableError(reason)
        pid = os.getpid()
        stem = f"{NAME_PREFIX}-{pid}-{_start_time(pid)}-{secrets.token_hex(4)}"
        names = {side: f"{stem}-{side}" for side in SIDES}
        guardian, fd = _start_guardian(list(names.values()))
        link = cls(names, guardian, fd)
        try:
            link._build()
        except BaseException:
            link.remove()
            raise
        return link

    def _build(self) -> None:
        for side in SIDES:
            _run(["ip", "netns", "add", self.names[side]])
        _run(["ip", "link", "add", VETH["rig"], "netns", self.names["rig"], "type", "veth",
              "peer", "name", VETH["ecu"], "netns", self.names["ecu"]])  # fmt: skip
        prefix = SUBNET.rsplit("/", 1)[1]
        for side in SIDES:
            ns = self.names[side]
            _run(["ip", "-n", ns, "link", "set", "lo", "up"])
            # no IPv6 link-local address: no neighbour discovery chatter on the link (DDS uses IPv4)
            _run(["ip", "-n", ns, "link", "set", VETH[side], "addrgenmode", "none"], check=False)
            _run(["ip", "-n", ns, "addr", "add", f"{ADDRESSES[side]}/{prefix}", "dev", VETH[side]])
            _run(["ip", "-n", ns, "link", "set", VETH[side], "up"])
            _run(["ip", "netns", "exec", ns, "nft", "-f", "-"], stdin=link_faults.table_script(VETH[side]))
        for side in SIDES:
            self._wait_running(side)

    def _wait_running(self, side: str) -> None:
        """Wait until the kernel has the veth end's operational state up (IFF_RUNNING).

        The kernel sets it up to a second after the link is set up (its link-watch events are
        rate-limited), and Fast DDS leaves out an interface that is not running when a
        participant starts, for that participant's life: a node started earlier would not use
        the link at all (seen: it joined its discovery multicast group on loopback only).
        """
        path = f"/sys/class/net/{VETH[side]}/operstate"
        deadline = time.monotonic() + LINK_UP_TIMEOUT_S
        while self.run(side, ["cat", path]).stdout.strip() != "up":
            if time.monotonic() > deadline:
                where = f"{VETH[side]} in {self.names[side]}"
                raise LinkError(f"two-host link: {where} not up within {LINK_UP_TIMEOUT_S:g} s")
            time.sleep(0.02)

    def address(self, side: str) -> str:
        """The address of ``side``'s end of the link."""
        return ADDRESSES[_side(side)]

    def peer_address(self, side: str) -> str:
        """The address of the other end, as seen from ``side``."""
        return ADDRESSES[SIDES[1 - SIDES.index(_side(side))]]

    def command(self, side: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``side``'s namespace (``ip netns exec`` execs it: the pid is argv's)."""
        return ["ip", "netns", "exec", self.names[_side(side)], *argv]

    def run(self, side: str, argv: Sequence[str], stdin: str | None = None) -> subprocess.CompletedProcess[str]:
        """Run a short command inside ``side``'s namespace; LinkError if it fails."""
        return _run(self.command(side, argv), stdin=stdin)

    def loss(self, pct: float) -> None:
        """Drop ``pct`` % of the UDP packets, both ways, at random (0: off)."""
        self._loss_pct = link_faults.check_loss(pct)
        self._apply_faults()

    def partition(self, on: bool) -> None:
        """Drop every packet, both ways (on), or none (off)."""
        self._partitioned = bool(on)
        self._apply_faults()

    def rate(self, rate: str | None) -> None:
        """Limit each direction to ``rate`` (a tc rate, e.g. ``2mbit``) with tbf; None: no limit."""
        bps = link_faults.parse_rate(rate) if rate is not None else None
        for side in SIDES:
            if bps is None:
                _run(["tc", "-n", self.names[side], "qdisc", "del", "dev", VETH[side], "root"], check=False)
            else:
                _run(["tc", "-n", self.names[side], *link_faults.tbf_args(VETH[side], bps)])
        self.rate_bps = bps

    def _apply_faults(self) -> None:
        script = link_faults.faults_script(self._loss_pct, self._partitioned)
        for side in SIDES:
            self.run(side, ["nft", "-f", "-"], stdin=script)

    def counters(self) -> LinkCounters:
        """Packets each namespace's rules counted, and its qdisc's figures (for summary.json)."""
        sides = {}
        for side in SIDES:
            packets = link_faults.parse_counters(self.run(side, ["nft", "-j", "list", "counters"]).stdout)
            tc = _run(["tc", "-n", self.names[side], "-s", "-j", "qdisc", "show", "dev", VETH[side]]).stdout
            sides[side] = SideCounters(packets.get("udp_in", 0), packets.get("loss_drop", 0),
                                       packets.get("partition_drop", 0), link_faults.parse_qdisc(tc))  # fmt: skip
        return LinkCounters(sides["rig"], sides["ecu"])

    def remove(self) -> list[str]:
        """End any process left inside, delete both namespaces (and so the veth pair) and stop the
        guardian.  Safe to call more than once; returns the names deleted."""
        try:
            deleted = teardown(list(self.names.values()))
        finally:
            if not self.removed:
                self.removed = True
                with contextlib.suppress(OSError):
                    os.close(self._guard_fd)  # the guardian sees end-of-file, finds nothing left, exits
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self._guardian.wait(timeout=10)
        return deleted

    @property
    def guardian_pid(self) -> int:
        return self._guardian.pid

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.remove()


def _side(side: str) -> str:
    if side not in SIDES:
        raise ValueError(f"side {side!r}: allowed: {', '.join(SIDES)}")
    return side


def _start_guardian(names: list[str]) -> tuple[subprocess.Popen[bytes], int]:
    """A process that waits for end-of-file on a pipe whose only write end the owner holds, then
    removes the namespaces.  End-of-file comes when the owner closes it (:meth:`Link.remove`) or
    dies, by any signal.  (PR_SET_PDEATHSIG alone would fire when the *thread* that started the
    guardian ends, not the process.)  In a session of its own: a terminal's Ctrl-C does not reach it."""
    read_fd, write_fd = os.pipe()  # not inherited by the owner's other children (O_CLOEXEC)
    package_root = str(Path(__file__).resolve().parents[2])
    code = (
        f"import sys; sys.path.insert(0, {package_root!r}); "
        "from halfcar_ros.graph.netns import guard_main; guard_main()"
    )
    try:
        guardian = subprocess.Popen(
            [sys.executable, "-c", code, str(read_fd), *names],
            pass_fds=(read_fd,),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            start_new_session=True,
        )
    except OSError as exc:
        os.close(write_fd)
        raise LinkError(f"two-host link: cannot start its guardian process ({exc})") from None
    finally:
        os.close(read_fd)
    return guardian, write_fd


class _SignalledError(Exception):
    pass


def _stop_waiting(_signum: int, _frame: object) -> None:
    raise _SignalledError


def guard_main() -> None:
    """The guardian's body: ``guard_main`` READ_FD NAME...; blocks until end-of-file, then removes."""
    read_fd, names = int(sys.argv[1]), sys.argv[2:]
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGPIPE):
        signal.signal(sig, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop_waiting)  # SIGTERM: remove now
    with contextlib.suppress(OSError, _SignalledError):
        while os.read(read_fd, 4096):
            pass
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        teardown(names)
    except LinkError as exc:
        with contextlib.suppress(OSError):
            print(f"{exc} (guardian of {', '.join(names)})", file=sys.stderr, flush=True)
        raise SystemExit(1) from None
