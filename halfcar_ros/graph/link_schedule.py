"""The link's faults of a two-host run (``--link-loss``, ``--link-partition``, ``--link-rate``), in time.

Timed like ``--kill``, from the plant's start of stepping: the loss and the rate limit hold for
the whole run (on from before the first node starts, off when the graph has finished), the
partition from T0 to T1 seconds after the plant started (ended early if the run ends first).
Each fault prints one line when it starts and one when it ends, and is listed in summary.json
with the packets its rules dropped (its own nftables counter, or for the rate tbf's drops).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from halfcar_ros.cli.common import UsageError
from halfcar_ros.graph.link_faults import LinkInputError, check_loss, parse_rate
from halfcar_ros.graph.netns import SIDES, Link, LinkCounters

PARTITION_FORM = "T0:T1, seconds after the plant started with 0 <= T0 < T1 (e.g. 3:5)"


@dataclass(frozen=True)
class LinkFaultPlan:
    """The link faults of a run, checked: loss [%], partition (T0, T1) [s], rate (as given, in bit/s)."""

    loss_pct: float | None = None
    partition: tuple[float, float] | None = None
    rate: str | None = None
    rate_bps: int | None = None

    def given(self) -> list[str]:
        """The options given (for the 'requires --two-hosts' error)."""
        return [name for name, value in (("--link-loss", self.loss_pct), ("--link-partition", self.partition),
                                         ("--link-rate", self.rate)) if value is not None]  # fmt: skip


def _allowed(exc: LinkInputError) -> str:
    return str(exc).split(": ", 1)[1]


def parse_partition(text: str) -> tuple[float, float]:
    """``T0:T1`` -> (T0, T1); UsageError naming the option and the form allowed."""
    first, sep, second = text.partition(":")
    try:
        t0, t1 = float(first), float(second)
    except ValueError:
        t0 = t1 = math.nan
    if not sep or not (0.0 <= t0 < t1 < math.inf):
        raise UsageError(f"--link-partition {text}: allowed: {PARTITION_FORM}")
    return t0, t1


def parse_link_faults(loss: str | None, partition: str | None, rate: str | None) -> LinkFaultPlan:
    """The options' values checked (UsageError, one line naming the option and what is allowed)."""
    try:
        loss_pct = check_loss(float(loss)) if loss is not None else None
    except (LinkInputError, ValueError):
        raise UsageError(f"--link-loss {loss}: allowed: a percentage 0..100 (e.g. 5)") from None
    try:
        bps = parse_rate(rate) if rate is not None else None
    except LinkInputError as exc:
        raise UsageError(f"--link-rate {rate}: {_allowed(exc)}") from None
    window = parse_partition(partition) if partition is not None else None
    return LinkFaultPlan(loss_pct, window, rate, bps)


def _say(text: str) -> None:
    print(f"[run_graph] link fault: {text}", flush=True)


class LinkSchedule:
    """Carries out a :class:`LinkFaultPlan` on a link: :meth:`begin`, :meth:`poll` (elapsed time since
    the plant started), :meth:`finish` (before the link is removed); :attr:`entries` for summary.json."""

    def __init__(self, plan: LinkFaultPlan, link: Link) -> None:
        self.plan = plan
        self.link = link
        self.entries: list[dict[str, Any]] = []
        self._started: dict[str, float] = {}  # fault -> monotonic time it started
        self._partition_done = False

    def begin(self) -> None:
        """The whole-run faults on (before the first node starts)."""
        if self.plan.rate is not None:
            self.link.rate(self.plan.rate)
            self._started["rate"] = time.monotonic()
            _say(f"rate limit {self.plan.rate} ({self.plan.rate_bps} bit/s each way, tbf) on for the whole run")
        if self.plan.loss_pct is not None:
            self.link.loss(self.plan.loss_pct)
            self._started["loss"] = time.monotonic()
            _say(f"loss {self.plan.loss_pct:g} % of UDP packets, both ways, on for the whole run")

    def poll(self, elapsed: float) -> None:
        """The partition on at T0, off at T1 (seconds since the plant started)."""
        window = self.plan.partition
        if window is None or self._partition_done:
            return
        if "partition" not in self._started and elapsed >= window[0]:
            self.link.partition(True)
            self._started["partition"] = time.monotonic()
            _say(f"partition on (every packet dropped, both ways) {elapsed:.2f} s after the plant started")
        if "partition" in self._started and elapsed >= window[1]:
            self._end_partition(f"{elapsed:.2f} s after the plant started")

    def _end_partition(self, when: str) -> None:
        self.link.partition(False)
        self._partition_done = True
        ended = time.monotonic()
        dropped = self._dropped(self.link.counters(), "partition")
        self._record("partition", ended, dropped, {"planned_s": list(self.plan.partition or ())})
        _say(f"partition off {when}: {dropped['dropped_packets']} packets dropped")

    def finish(self, origin: float | None) -> None:
        """Everything off (the graph has finished or failed); the entries get their times from ``origin``
        (the plant's start, monotonic; None: it never started)."""
        if "partition" in self._started and not self._partition_done:
            self._end_partition("at the run's end (before T1)")
        ended = time.monotonic()
        if "loss" in self._started:
            self.link.loss(0.0)
            dropped = self._dropped(self.link.counters(), "loss")
            self._record("loss", ended, dropped, {"pct": self.plan.loss_pct, "planned_s": "whole run"})
            _say(f"loss {self.plan.loss_pct:g} % off at the run's end: {dropped['dropped_packets']} packets dropped")
        if "rate" in self._started:
            counters = self.link.counters()
            self.link.rate(None)
            dropped = self._dropped(counters, "rate")
            self._record("rate", ended, dropped, {"rate": self.plan.rate, "bps": self.plan.rate_bps,
                                                  "planned_s": "whole run"})  # fmt: skip
            _say(f"rate limit {self.plan.rate} off at the run's end: tbf dropped {dropped['dropped_packets']} packets")
        for entry in self.entries:
            for key in ("started_s", "ended_s"):
                entry[key] = round(entry[key] - origin, 4) if origin is not None else None

    def _record(self, fault: str, ended: float, dropped: dict[str, Any], extra: dict[str, Any]) -> None:
        started = self._started[fault]
        wall = time.time() - time.monotonic()  # wall-clock time of monotonic 0, for the bag's time stamps
        times = {"started_s": started, "ended_s": ended}
        times.update(wall_time_started=wall + started, wall_time_ended=wall + ended)
        self.entries.append({"fault": fault, **extra, **times, **dropped})

    @staticmethod
    def _dropped(counters: LinkCounters, fault: str) -> dict[str, Any]:
        """The packets ``fault``'s rules dropped, in all and by the side whose rules dropped them."""
        by_side: dict[str, int] = {}
        extra: dict[str, Any] = {}
        for side in SIDES:
            c = getattr(counters, side)
            if fault == "rate":
                by_side[side] = c.qdisc.dropped_packets if c.qdisc is not None else 0
                extra.setdefault("tbf_overlimits", 0)
                extra["tbf_overlimits"] += c.qdisc.overlimits if c.qdisc is not None else 0
            else:
                by_side[side] = c.loss_dropped_packets if fault == "loss" else c.partition_dropped_packets
        # the rules that drop on a side act on what arrives there; tbf on what leaves it
        where = "sent_from" if fault == "rate" else "arriving_at"
        return {"dropped_packets": sum(by_side.values()), f"dropped_packets_{where}": by_side, **extra,
                "udp_packets_in": {side: getattr(counters, side).udp_in_packets for side in SIDES}}  # fmt: skip

    def not_done(self) -> list[str]:
        """One notice for a partition the run ended before."""
        window = self.plan.partition
        if window is not None and "partition" not in self._started:
            return [f"--link-partition {window[0]:g}:{window[1]:g} did not happen: the run ended first"]
        return []
