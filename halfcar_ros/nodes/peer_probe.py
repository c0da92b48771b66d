"""Whether this process's participant receives what a peer sends: the peer's latched announcement as the probe.

Fast DDS 2.14's shared-memory transport can leave a participant deaf to a peer: a process that starts
on the ports of one SIGKILLed moments before (a controller restarted mid-run), rarely. Writers and
readers still match; only the data never comes (eProsima/Fast-DDS#5053, #5469). The fix proposed
there (#4737, not in 2.14) traces it to the reset of the dead process's port, which removes a segment
the peer's writer may still hold and go on writing to.

Every graph node announces its parameters once, latched (reliable, transient local), on
``PARAMETERS_TOPIC``. A participant that can receive anything from a peer therefore has the peer's
announcement within moments of matching its writer, whether or not the peer has started stepping. A
peer seen for :data:`PROBE_TIMEOUT_S` without its announcement arriving means the path from it is
broken, and a new participant (new ports) is the way out (:mod:`~halfcar_ros.nodes.runner`).
"""

from __future__ import annotations

import json
from typing import Any

from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from halfcar_ros.nodes.polling import take_messages

#: How long a peer may be seen without its announcement arriving before the path from it counts as
#: broken [s]. A working path delivers a latched sample in milliseconds to a second, even on a loaded machine.
PROBE_TIMEOUT_S = 5.0
#: The probe's reader keeps this many announcements (one per graph node, and some to spare).
PROBE_DEPTH = 100


class PeerProbe:
    """Heard or deaf: whether the announcement of the node with role ``role`` has arrived.

    ``reader``: a raw subscription of ``PARAMETERS_TOPIC`` with ``latched_qos(PROBE_DEPTH)``, taken
    by hand (``HalfcarNode.untaken_reader``).
    """

    def __init__(self, reader: Any, role: str, timeout_s: float = PROBE_TIMEOUT_S) -> None:
        self.reader = reader
        self.role = role
        self.timeout_s = timeout_s
        self.heard = False
        self.seen_since: float | None = None

    def hear(self) -> bool:
        """Take the announcements that have arrived; whether the peer's is among them (so far)."""
        if not self.heard:
            for blob, _info in take_messages(self.reader):
                if self._is_peer(blob):
                    self.heard = True
        return self.heard

    def deaf(self, peer_present: bool, now: float) -> bool:
        """Whether the peer has been present (its writers matched) for ``timeout_s`` without being heard."""
        if self.hear():
            return False
        if not peer_present:
            self.seen_since = None
            return False
        if self.seen_since is None:
            self.seen_since = now
        return now - self.seen_since >= self.timeout_s

    def _is_peer(self, blob: bytes) -> bool:
        try:
            body = json.loads(deserialize_message(blob, String).data)
        except (ValueError, TypeError):
            return False
        return isinstance(body, dict) and body.get("role") == self.role
