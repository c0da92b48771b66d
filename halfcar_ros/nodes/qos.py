"""The QoS profiles of the graph's topics, as rclpy objects (the policies themselves: ``topics.GRAPH_QOS``).

RELIABLE, TRANSIENT_LOCAL, KEEP_LAST: nothing is dropped while a reader keeps up, and a reader that
matches late (discovery on a loaded machine takes seconds) still receives what was published
before it.  A subscriber requesting VOLATILE is compatible too.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from halfcar_ros.topics import GRAPH_QOS

#: lockstep QoS history depth (messages kept by each writer for late or slow readers).
LOCKSTEP_DEPTH = GRAPH_QOS["lockstep"].depth
#: realtime QoS history depth.
REALTIME_DEPTH = GRAPH_QOS["realtime"].depth
#: realtime: history depth of a reader that only ever uses the newest message (:func:`latest_only_qos`).
LATEST_ONLY_DEPTH = 10


def qos_for(mode: str) -> QoSProfile:
    """The QoS of every /halfcar/* topic and /clock in ``mode``: :data:`halfcar_ros.topics.GRAPH_QOS`."""
    spec = GRAPH_QOS["lockstep" if mode == "lockstep" else "realtime"]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST if spec.history == "keep_last" else HistoryPolicy.KEEP_ALL,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if spec.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


def every_nth_depth(depth: int, every: int) -> int:
    """The history depth of a topic published every ``every`` steps that keeps the time ``depth`` keeps
    of a topic published every step (``/clock``: 30000 / 25 = 1200 in realtime, 30 s as every topic).

    A per-step depth on such a topic would hold ``every`` times that span in the writer's history:
    memory that grows for minutes (at 40 Hz, 12.5 min to fill 30000) before it stays flat.
    """
    return max(LATEST_ONLY_DEPTH, -(-depth // max(every, 1)))


def with_depth(qos: QoSProfile, depth: int) -> QoSProfile:
    """``qos`` with its history depth set to ``depth`` (every other policy kept)."""
    return QoSProfile(history=qos.history, depth=depth, reliability=qos.reliability, durability=qos.durability)


def latest_only_qos() -> QoSProfile:
    """BEST_EFFORT, VOLATILE, KEEP_LAST :data:`LATEST_ONLY_DEPTH`: a realtime reader that uses the newest message.

    The realtime controller's states and the realtime plant's commands.  Volatile: a controller
    (re)started mid-run is not sent the writer's history (seconds of old states) but the states
    from its match on.  Best effort: a lost sample is superseded by the next one a period later,
    where a reliable reader would hold every later sample back until the lost one is repaired
    (a heartbeat period, 50 ms: over a link losing 2 % of its packets, 58 % of the plant's steps
    ran passive; doc/two-hosts.md).  The recorder reads the same topics reliably.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=LATEST_ONLY_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos(depth: int = 1) -> QoSProfile:
    """RELIABLE, TRANSIENT_LOCAL, KEEP_LAST ``depth``: one message per writer that every later reader gets."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
