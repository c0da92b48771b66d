"""The loop of an event-driven node: block until an input has a message (or a timeout), then let the node take it.

The node's inputs are subscriptions outside the executor (``HalfcarNode.untaken_reader``); the
loop waits on them in ``rcl_wait`` (the GIL released) and calls the node's ``on_wake``, which
takes what has arrived and acts on it.  A message therefore costs one wake-up of the node's thread
and no executor dispatch.  A node with no inputs to wait on is woken by the timeout alone: a
timed poll that takes its messages in bursts.  The loop itself, with the executor's turn between
wakes, is :class:`~halfcar_ros.nodes.composed.Composed` (one node or several of one process).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Protocol

from rclpy.context import Context
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription


class Every:
    """``due(now)``: true once every ``period_s`` (the first time at once): a node's periodic work in ``on_wake``."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.last = float("-inf")

    def due(self, now: float) -> bool:
        if now - self.last < self.period_s:
            return False
        self.last = now
        return True


class Waiting(Protocol):
    """What a node offers the loop."""

    def wait_inputs(self) -> Sequence[Subscription]: ...

    def wait_timeout_s(self) -> float: ...

    def on_wake(self) -> None: ...


class InputWait:
    """``wait(subscriptions, timeout)``: return when one of them has a message or the timeout has passed."""

    def __init__(self, context: Context) -> None:
        self.context = context
        self._wait_set: Any = None
        self._size = -1

    def wait(self, subscriptions: Sequence[Subscription], timeout_s: float) -> None:
        if not subscriptions:
            time.sleep(max(timeout_s, 0.0))
            return
        handle = self.context.handle
        if handle is None:
            return
        # the handles are held for the wait (entered in order, left in reverse, as a with-block would)
        handles = [handle, *(sub.handle for sub in subscriptions)]
        entered = 0
        try:
            for h in handles:
                h.__enter__()
                entered += 1
            if self._size != len(subscriptions):
                self._wait_set = _rclpy.WaitSet(len(subscriptions), 0, 0, 0, 0, 0, handle)
                self._size = len(subscriptions)
            wait_set = self._wait_set
            wait_set.clear_entities()
            for h in handles[1:]:
                wait_set.add_subscription(h)
            wait_set.wait(max(int(timeout_s * 1e9), 0))
        finally:
            for h in reversed(handles[:entered]):
                h.__exit__(None, None, None)
