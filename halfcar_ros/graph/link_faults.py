"""The faults of the emulated two-host link, as rules inside its two network namespaces only.

* loss: nftables drops that share of the UDP packets arriving over the veth, in each namespace,
  so both directions (``numgen random mod 10000 < 100 * pct``: hundredths of a percent);
* partition: nftables drops every packet arriving over the veth, in each namespace;
* rate: a tbf qdisc on both veth ends (each end shapes what it sends), so both directions.

Every drop rule counts into a named nftables counter, which survives the rules being rebuilt,
so the packets a fault dropped are known for the run's summary.  This module builds the rule
texts, validates the inputs (one-line errors) and reads the counters; :mod:`netns` runs them.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass
from typing import Any

#: The nftables table (family inet) in each namespace.
TABLE = "halfcar_link"
#: Named counters: UDP packets that arrived over the veth (before any fault), and the drops.
COUNTERS = ("udp_in", "loss_drop", "partition_drop")
#: tbf: the queue holds this much time at the link's rate before it drops [ms].
TBF_LATENCY_MS = 100
#: tbf: at least this burst [bytes] (four full Ethernet frames), else 10 ms at the link's rate.
TBF_MIN_BURST_BYTES = 4 * 1514
#: Rates allowed: 1 kbit/s (a full frame every 12 s) to 100 Gbit/s.
RATE_MIN_BPS = 1_000
RATE_MAX_BPS = 100_000_000_000

# tc's units (tc(8), "RATES"): bit-based and byte-based ("bps" is bytes per second), SI and IEC.
_RATE_UNITS = {
    "bit": 1, "kbit": 10**3, "mbit": 10**6, "gbit": 10**9, "tbit": 10**12,
    "kibit": 2**10, "mibit": 2**20, "gibit": 2**30, "tibit": 2**40,
    "bps": 8, "kbps": 8 * 10**3, "mbps": 8 * 10**6, "gbps": 8 * 10**9, "tbps": 8 * 10**12,
    "kibps": 8 * 2**10, "mibps": 8 * 2**20, "gibps": 8 * 2**30, "tibps": 8 * 2**40,
}  # fmt: skip
_RATE = re.compile(r"^([0-9]+(?:\.[0-9]+)?)([a-z]+)$")


class LinkInputError(ValueError):
    """A link fault's input outside what is allowed: a one-line message naming the input."""


def check_loss(pct: float) -> float:
    """``pct`` as a float when it is a finite number in 0..100; else :class:`LinkInputError`."""
    try:
        value = float(pct)
    except (TypeError, ValueError):
        value = math.nan
    if not 0.0 <= value <= 100.0:
        raise LinkInputError(f"link loss {pct!r}: allowed: a percentage 0..100 (e.g. 5)")
    return value


def parse_rate(text: str) -> int:
    """A tc rate (a number and a unit: ``2mbit``, ``500kbit``, ``1mbps`` = bytes) in bit/s.

    The unit is required (a bare number would mean bytes to tc and bits to a reader); the result
    is passed to tc as ``<bits>bit``, so tc reads exactly this value.
    """
    match = _RATE.match(str(text).strip().lower())
    factor = _RATE_UNITS.get(match.group(2)) if match else None
    bps = round(float(match.group(1)) * factor) if match and factor else 0
    if not RATE_MIN_BPS <= bps <= RATE_MAX_BPS:
        raise LinkInputError(
            f"link rate {text!r}: allowed: a number and a tc unit (bit, kbit, mbit, gbit, or bps, kbps, mbps "
            "for bytes; kibit, mibit, ... too) from 1kbit to 100gbit, e.g. 2mbit"
        )
    return bps


def table_script(veth: str) -> str:
    """The nft script that creates the table: counters, the input hook and an empty ``faults`` chain."""
    counters = "".join(f"  counter {name} {{ }}\n" for name in COUNTERS)
    return (
        f"table inet {TABLE} {{\n{counters}"
        "  chain input {\n"
        "    type filter hook input priority 0; policy accept;\n"
        f'    iifname "{veth}" meta l4proto udp counter name udp_in\n'
        f'    iifname "{veth}" jump faults\n'
        "  }\n"
        "  chain faults {\n  }\n"
        "}\n"
    )


def faults_script(loss_pct: float, partitioned: bool) -> str:
    """The nft script that replaces the ``faults`` chain's rules (atomically: one transaction)."""
    lines = [f"flush chain inet {TABLE} faults"]
    if partitioned:
        lines.append(f"add rule inet {TABLE} faults counter name partition_drop drop")
    threshold = round(100 * loss_pct)
    if threshold > 0:
        lines.append(
            f"add rule inet {TABLE} faults meta l4proto udp numgen random mod 10000 < {threshold} "
            "counter name loss_drop drop"
        )
    return "\n".join(lines) + "\n"


def tbf_args(veth: str, bps: int) -> list[str]:
    """``tc`` arguments that install (or replace) the tbf qdisc of ``bps`` bit/s on ``veth``."""
    burst = max(TBF_MIN_BURST_BYTES, round(bps / 8 * 0.010))
    return ["qdisc", "replace", "dev", veth, "root", "tbf", "rate", f"{bps}bit", "burst", str(burst),
            "latency", f"{TBF_LATENCY_MS}ms"]  # fmt: skip


@dataclass(frozen=True)
class QdiscStats:
    """The veth end's root qdisc: its kind and what it sent and dropped (``tc -s``)."""

    kind: str
    sent_bytes: int
    sent_packets: int
    dropped_packets: int
    overlimits: int


@dataclass(frozen=True)
class SideCounters:
    """What one namespace's rules counted: UDP packets in over the veth, and the drops of each fault."""

    udp_in_packets: int
    loss_dropped_packets: int
    partition_dropped_packets: int
    qdisc: QdiscStats | None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def parse_counters(nft_json: str) -> dict[str, int]:
    """Packets per named counter from ``nft -j list counters table inet TABLE``."""
    packets: dict[str, int] = {}
    for item in json.loads(nft_json).get("nftables", []):
        counter = item.get("counter") if isinstance(item, dict) else None
        if isinstance(counter, dict) and counter.get("table") == TABLE:
            packets[str(counter["name"])] = int(counter.get("packets", 0))
    return packets


def parse_qdisc(tc_json: str) -> QdiscStats | None:
    """The root tbf qdisc from ``tc -s -j qdisc show dev VETH``; None when there is none."""
    for item in json.loads(tc_json or "[]"):
        if isinstance(item, dict) and item.get("root") and item.get("kind") == "tbf":
            return QdiscStats("tbf", int(item.get("bytes", 0)), int(item.get("packets", 0)),
                              int(item.get("drops", 0)), int(item.get("overlimits", 0)))  # fmt: skip
    return None
