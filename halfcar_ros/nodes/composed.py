"""Several nodes in one process and one thread, in the spirit of ROS 2 component containers.

Each node stays its own rclpy node, with its name, parameters and topics; they share one Context,
one executor (their parameter services and any plain rclpy node of the process) and one loop:
in lockstep the wait loop over all their inputs, in realtime the plant's rate loop, with every
other node taking what has arrived right after each tick (outside the tick's deadline).  Messages between the nodes are
delivered inside the process, with no thread woken.  In lockstep, with several nodes, a turn that
moved a message (in or out) is followed by the next turn at once, without ``rcl_wait``: what one node
published is already in the reader of another, and a wait would only say so.  (A lone node's
answer comes from another process: it waits.)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from rclpy.context import Context
from rclpy.executors import Executor

from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.rate_loop import SERVICE_PERIOD_S, RateLoop
from halfcar_ros.nodes.wait_loop import InputWait


def messages_moved(nodes: Sequence[HalfcarNode]) -> int:
    """How many messages ``nodes`` have taken and published so far (their counters)."""
    return sum(node.counters.msgs_in + node.counters.msgs_out for node in nodes)


class Composed:
    """The loop of ``nodes`` (HalfcarNodes) and of the ``executor`` (everything else in the process)."""

    def __init__(self, context: Context, executor: Executor, nodes: Sequence[HalfcarNode]) -> None:
        self.context = context
        self.executor = executor
        self.nodes = list(nodes)
        shared = len(self.nodes) > 1
        for node in self.nodes:
            node.shares_loop = shared
        self.waiter = InputWait(context)
        self._serviced = time.perf_counter()
        #: whether the last turn moved a message: the next one then takes its inputs without waiting
        self._moved = False
        self._skips_waits = shared

    def step(self, timeout_s: float = 0.05, service_every_s: float = SERVICE_PERIOD_S) -> None:
        """One wait (until an input of any node has a message, at most ``timeout_s``), then every node's turn:
        first the nodes the loop waited on (in lockstep the plant and the controller, whose answer the
        other end is waiting for), then the timed ones (the road's rows ahead, the observers).  The wait is
        left out after a turn that moved a message (see the module's docstring)."""
        live = [node for node in self.nodes if not node.done]
        waits = [node.wait_inputs() for node in live]
        if not self._moved:
            self.waiter.wait(
                [sub for subs in waits for sub in subs], min([timeout_s, *(n.wait_timeout_s() for n in live)])
            )
        waited_on = [node for node, subs in zip(live, waits, strict=True) if subs]
        before = messages_moved(live) if self._skips_waits else 0
        for node in (*waited_on, *(node for node in live if node not in waited_on)):
            if not node.done:
                node.on_wake()
        self._moved = self._skips_waits and messages_moved(live) != before
        now = time.perf_counter()
        if now - self._serviced >= service_every_s:
            self.executor.spin_once(timeout_sec=0.0)
            self._serviced = now

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, step_s: float = 0.002) -> bool:
        """Step until ``condition()`` or ``timeout_s`` [s]; ``condition()``'s last value (for tests and tools).

        Each step waits at most ``step_s`` and gives the executor a turn (plain rclpy nodes with
        callbacks beside the graph's, as in the tests).
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            self.step(timeout_s=step_s, service_every_s=0.0)
        return bool(condition())

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Run until ``should_stop()`` or every node is done: realtime on the plant's rate loop."""

        def stop() -> bool:
            return should_stop() or all(node.done for node in self.nodes)

        clock = next((n for n in self.nodes if n.mode == "realtime" and n.tick_rate_hz() is not None), None)
        if clock is None:
            while not stop():
                self.step()
            return
        rate = clock.tick_rate_hz()
        assert rate is not None
        loop = RateLoop(rate, capacity=int(clock.params.sim.duration * rate) + 10)
        clock.rate_loop = loop
        others = [node for node in self.nodes if node is not clock]

        def between() -> None:
            for node in others:  # every node takes what the tick brought: the work stays even, tick by tick
                if not node.done:
                    node.on_wake()

        loop.run(self.executor, clock.tick, stop, between)
        clock.counters.deadline_misses = loop.stats.deadline_misses
