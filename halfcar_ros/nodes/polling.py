"""Subscriptions taken by hand, outside the executor: messages in bursts, with no callback per message.

An observer that needs messages in bursts (every few ms) rather than one by one creates its reader
on a helper node that is added to no executor (``HalfcarNode.untaken_reader``): a message costs no
executor wake-up and no callback dispatch until the node takes it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any


def ignore_message(_blob: bytes) -> None:
    """Callback of a subscription taken by hand (never called: its node is in no executor)."""


def take_messages(subscription: Any, limit: int = 0) -> Iterator[tuple[bytes, dict[str, Any]]]:
    """``(serialized message, message info)`` of what a raw subscription has received, in order.

    At most ``limit`` messages if > 0; stops early if the subscription is gone or the context
    shut down.  The info has the middleware's ``received_timestamp`` [ns, wall clock].  The
    subscription's handle is held once for the whole burst, not once per message (a pybind call
    pair per take on the hot paths).
    """
    handle = subscription.handle
    msg_type = subscription.msg_type
    try:
        handle.__enter__()
    except Exception:  # the subscription is gone
        return
    try:
        take = handle.take_message
        taken = 0
        while taken < limit or not limit:
            try:
                info = take(msg_type, True)
            except Exception:  # the context shut down
                return
            if info is None:
                return
            taken += 1
            yield info[0], info[1]
    finally:
        handle.__exit__(None, None, None)


class Polled:
    """A subscription taken by hand (see ``HalfcarNode.polled_subscription``)."""

    def __init__(
        self, subscription: Any, handler: Callable[[bytes], None], after: Callable[[], None] | None = None
    ) -> None:
        self.subscription = subscription
        self.handler = handler
        self.after = after

    def poll(self, limit: int = 0) -> int:
        """Hand the messages received so far (at most ``limit`` of them if > 0) to the handler, in order.

        Returns the number taken; ``after()`` runs once at the end if any was.
        """
        handler = self.handler
        taken = 0
        for blob, _info in take_messages(self.subscription, limit):
            taken += 1
            handler(blob)
        if taken and self.after is not None:
            self.after()
        return taken

    def get_publisher_count(self) -> int:
        return int(self.subscription.get_publisher_count())
