"""Watching for an external controller: ``python -m halfcar_ros.graph.controller_watch --mode MODE [--name NAME]``.

``run_graph --controller external[:NAME]`` starts this process (in the run's domain) and reads
what it writes, as it reads the nodes (:mod:`halfcar_ros.nodes.reports`): events in
``controller_watch.events.jsonl``, the summary in ``controller_watch.summary.json`` at the end.

Every :data:`POLL_S` it looks at the graph: the publishers of ``/halfcar/command`` and the
subscribers of ``/halfcar/state`` that are not run_graph's own nodes (``--ignore``, each with its
``<node>_poll`` helper).  A publisher matches when its QoS is compatible with the recorder's command
reader (and the lockstep plant's), a subscriber when the plant's state writer can serve it (:func:`mismatch`, on the QoS
``ros2 topic info -v`` shows).  Once a matching publisher (the node NAME, if given) and a
matching subscriber are there it reports ``external_matched``; until then, each change of what it
sees is one ``external_waiting`` event with a sentence for the user (e.g. a QoS mismatch and its
reason).  It also notes which of those nodes announced parameters on ``/halfcar/parameters``.
It runs until SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import time
from collections.abc import Sequence
from typing import Any

from halfcar_ros.nodes.command_publishers import known
from halfcar_ros.nodes.reports import EventLog, write_summary
from halfcar_ros.topics import COMMAND, PARAMETERS_TOPIC, STATE

NAME = "controller_watch"
#: How often the graph is looked at [s].
POLL_S = 0.1
MATCHED = "external_matched"
WAITING = "external_waiting"


def _qualified(info: Any) -> tuple[str, str]:
    return str(info.node_name), str(info.node_namespace or "/")


class Watch:
    """The graph's view from this process: foreign endpoints, their QoS verdicts, announcements."""

    def __init__(self, node: Any, mode: str, name: str, ignore: Sequence[str]) -> None:
        from std_msgs.msg import String

        from halfcar_ros.nodes.qos import latched_qos, qos_for

        self.node = node
        self.name = name
        self.ignore = {n for base in ignore for n in (base, f"{base}_poll")} | {node.get_name()}
        self.plant_qos = qos_for(mode)
        self.announced: set[str] = set()
        #: every foreign publisher of /halfcar/command seen: (node, namespace) -> matched
        self.publishers: dict[tuple[str, str], bool] = {}
        self.events = EventLog(NAME)
        self.matched_at: float | None = None
        self.started = time.monotonic()
        self._said = ""
        node.create_subscription(String, PARAMETERS_TOPIC, self.on_announcement, latched_qos(depth=100))

    def on_announcement(self, msg: Any) -> None:
        with contextlib.suppress(ValueError, TypeError, AttributeError):
            body = json.loads(msg.data)
            self.announced.add(str(body["node"]))

    def look(self) -> None:
        """One look at the graph: record the publishers, report a match or what is still missing."""
        reasons: list[str] = []
        commanding = []
        for info in self.node.get_publishers_info_by_topic(COMMAND.name):
            who = _qualified(info)
            if who[0] in self.ignore or not known(info):
                continue
            reason = mismatch(info.qos_profile, self.plant_qos)
            ok = reason is None
            self.publishers[who] = self.publishers.get(who, False) or ok
            if not ok:
                reasons.append(
                    f"{_fq(who)} publishes {COMMAND.name} with a QoS the recorder's reader rejects: {reason}"
                )
            elif not self.name or who[0] == self.name:
                commanding.append(who)
            else:
                reasons.append(f"{_fq(who)} publishes {COMMAND.name}, but the controller expected is '{self.name}'")
        listening = []
        for info in self.node.get_subscriptions_info_by_topic(STATE.name):
            who = _qualified(info)
            if who[0] in self.ignore or not known(info):
                continue
            reason = mismatch(self.plant_qos, info.qos_profile)
            if reason is not None:
                reasons.append(f"{_fq(who)} subscribes {STATE.name} with a QoS the plant's writer rejects: {reason}")
            else:
                listening.append(who)
        if self.matched_at is None and commanding and listening:
            self.matched_at = time.monotonic()
            nodes = [{"node": n, "namespace": ns} for n, ns in commanding]
            self.events.write(_event(MATCHED, nodes=nodes, after_s=round(self.matched_at - self.started, 3)))
            return
        if self.matched_at is None:
            if not commanding:
                reasons.append(f"no node publishes {COMMAND.name}" + (f" as '{self.name}'" if self.name else ""))
            if not listening:
                reasons.append(f"no node subscribes {STATE.name}")
            text = "; ".join(reasons)
            if text != self._said:
                self._said = text
                self.events.write(_event(WAITING, status=text))

    def summary(self) -> dict[str, Any]:
        return {
            "node": NAME,
            "expected_name": self.name or None,
            "matched_after_s": None if self.matched_at is None else round(self.matched_at - self.started, 3),
            "command_publishers": [
                {"node": n, "namespace": ns, "qos_matched": ok, "announced_parameters": n in self.announced}
                for (n, ns), ok in self.publishers.items()
            ],
        }


#: A deadline or lease at least this long is no deadline (the graph reports "infinite" as a huge duration) [ns].
_ENDLESS_NS = 10**15


def _limit_ns(duration: Any) -> int | None:
    ns = int(getattr(duration, "nanoseconds", 0))
    return ns if 0 < ns < _ENDLESS_NS else None


def _policy(profile: Any, name: str) -> str:
    return str(getattr(getattr(profile, name), "name", "")).upper()


def mismatch(offered: Any, requested: Any) -> str | None:
    """Why a writer offering ``offered`` cannot serve a reader requesting ``requested`` (rclpy QoS
    profiles), in DDS's request-offered rules; None if it can."""
    if _policy(offered, "reliability") == "BEST_EFFORT" and _policy(requested, "reliability") == "RELIABLE":
        return "the writer is BEST_EFFORT, the reader requests RELIABLE"
    if _policy(offered, "durability") == "VOLATILE" and _policy(requested, "durability") == "TRANSIENT_LOCAL":
        return "the writer is VOLATILE, the reader requests TRANSIENT_LOCAL"
    for name in ("deadline", "liveliness_lease_duration"):
        wanted = _limit_ns(getattr(requested, name))
        given = _limit_ns(getattr(offered, name))
        if wanted is not None and (given is None or given > wanted):
            offers = "none" if given is None else f"{given / 1e9:g} s"
            return f"the reader requests a {name} of {wanted / 1e9:g} s, the writer offers {offers}"
    if _policy(offered, "liveliness") == "AUTOMATIC" and _policy(requested, "liveliness") == "MANUAL_BY_TOPIC":
        return "the writer's liveliness is AUTOMATIC, the reader requests MANUAL_BY_TOPIC"
    return None


def _fq(who: tuple[str, str]) -> str:
    node, namespace = who
    return f"node {namespace.rstrip('/')}/{node}"


def _event(event: str, **fields: Any) -> str:
    from halfcar_ros.nodes.reports import event_text

    return event_text(NAME, event, fields)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="controller_watch", description=__doc__.split("\n\n")[0])
    parser.add_argument("--mode", required=True, choices=("lockstep", "realtime"))
    parser.add_argument("--name", default="", help="the external controller's node name (empty: any)")
    parser.add_argument("--ignore", default="", help="comma-separated node names of run_graph's own nodes")
    args = parser.parse_args(argv)
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from halfcar_ros.nodes.middleware import use_halfcar_dds_profile

    use_halfcar_dds_profile()
    stop = {"set": False}

    def on_signal(_signum: int, _frame: object) -> None:
        stop["set"] = True

    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = rclpy.create_node("halfcar_controller_watch", context=context, start_parameter_services=False)
    watch = Watch(node, args.mode, args.name, [n for n in args.ignore.split(",") if n])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        while not stop["set"]:
            executor.spin_once(timeout_sec=POLL_S)
            watch.look()
        executor.spin_once(timeout_sec=0.0)
        write_summary(watch.summary())
    finally:
        node.destroy_node()
        with contextlib.suppress(Exception):
            rclpy.shutdown(context=context)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
