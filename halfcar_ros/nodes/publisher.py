"""``Pub``: a node's publisher of serialized rows, with its count and its end-of-run acknowledgement wait."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.publisher import Publisher

from halfcar_ros.nodes.codec import Codec, codec
from halfcar_ros.topics import FloatArray, TopicLayout


class Pub:
    """A publisher of serialized messages: ``publish_values`` encodes with the layout's :class:`Codec`.

    ``wait(timeout)`` waits until every reliable reader has acknowledged what was sent (the end of
    a run), so the last messages are not lost with the process.
    """

    def __init__(self, publisher: Publisher, layout: TopicLayout | None = None) -> None:
        self.publisher = publisher
        #: the C publisher: serialized rows go straight to ``publish_raw`` (rclpy's ``publish`` adds two
        #: ``isinstance`` checks and attribute lookups per message on the hot paths)
        self._handle: Any = publisher.handle
        self.topic = str(publisher.topic_name)
        self.codec: Codec | None = codec(layout) if layout is not None else None
        self.count = 0
        self.stalls = 0

    def publish(self, blob: Any) -> None:
        """Publish serialized bytes (the graph's rows) or a message object (e.g. a ``String``)."""
        self.publisher.publish(blob)
        self.count += 1

    def publish_row(self, row: FloatArray) -> None:
        assert self.codec is not None
        self.publish_serialized(self.codec.encode(row))

    def publish_values(self, values: Sequence[float]) -> None:
        """Publish one row given as ``layout.size`` Python floats (the hot paths)."""
        assert self.codec is not None
        self.publish_serialized(self.codec.encode_values(values))

    def publish_serialized(self, blob: bytes) -> None:
        """Publish a serialized message (CDR bytes of the publisher's type)."""
        handle = self._handle
        with handle:
            handle.publish_raw(blob)
        self.count += 1

    def wait(self, timeout_s: float) -> bool:
        ok = bool(self.publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9))))
        if not ok:
            self.stalls += 1
        return ok
