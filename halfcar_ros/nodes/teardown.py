"""The end of a node's process: executor, node and rclpy shut down, under a watchdog that ends a hung teardown.

Fast DDS's participant teardown can hang (rarely; seen after a peer was SIGKILLed).  Once a node's
summary, acknowledged messages and closed bag are out, nothing it owes is left, so a teardown that
does not finish ends the process with the run's exit code instead of hanging it.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import re
import sys
import threading
from collections.abc import Callable
from typing import Any

#: How long a node's teardown (executor, node, rclpy shutdown) may take once its summary is out [s].
TEARDOWN_TIMEOUT_S = 5.0
#: If the watchdog's Python thread cannot run (a C call that hangs holding the GIL), faulthandler
#: ends the process this much later instead [s].
TEARDOWN_BACKSTOP_S = 5.0
#: The start of the one line the watchdog prints (run_graph looks for it in a node's log).
TEARDOWN_HUNG_TEXT = "teardown did not finish within"
#: The first line faulthandler prints when the backstop fires (``Timeout (0:00:10)!``).
FAULTHANDLER_TIMEOUT_LINE = re.compile(r"^Timeout \(\d+:\d\d:\d\d(\.\d+)?\)!$", re.MULTILINE)


class TeardownWatchdog:
    """Ends the process if its teardown hangs, once everything the node owes is out.

    * after ``timeout_s``, a daemon thread prints one line (``<what>: teardown did not finish
      within ...``) on stderr and exits with ``code()``, the run's exit code;
    * a hang inside a C call that holds the GIL stops that thread too: ``faulthandler``'s own
      thread (which needs no GIL) then, ``backstop_s`` later, prints every thread's stack on stderr
      and exits with code 1.  ``run_graph`` recognises both (:data:`TEARDOWN_HUNG_TEXT`,
      :data:`FAULTHANDLER_TIMEOUT_LINE`) in the node's log and counts the node as finished, with a
      warning, when its summary says it succeeded.

    :meth:`cancel` when the teardown has finished.
    """

    def __init__(
        self, timeout_s: float, code: Callable[[], int], what: str, backstop_s: float = TEARDOWN_BACKSTOP_S
    ) -> None:
        self.timeout_s = timeout_s
        self.code = code
        self.what = what
        self.timer = threading.Timer(timeout_s, self._expire)
        self.timer.daemon = True
        self.timer.start()
        faulthandler.dump_traceback_later(timeout_s + backstop_s, exit=True, file=sys.stderr)

    def _expire(self) -> None:
        code = self.code()
        print(f"{self.what}: {TEARDOWN_HUNG_TEXT} {self.timeout_s:g} s; exiting (code {code})", file=sys.stderr)
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)

    def cancel(self) -> None:
        self.timer.cancel()
        faulthandler.cancel_dump_traceback_later()


def shutdown_quietly(executor: Any, nodes: Any, context: Any, code: Callable[[], int], what: str) -> None:
    """Shut the executor down, destroy the node(s), shut rclpy down on the context(s): each step even if the one
    before failed.

    Under a :class:`TeardownWatchdog` (exit code ``code()``, name ``what`` in its line).
    """
    import rclpy

    watchdog = TeardownWatchdog(TEARDOWN_TIMEOUT_S, code, what)
    try:
        destroy_entities(executor, nodes)
        for each in context if isinstance(context, (list, tuple)) else [context]:
            with contextlib.suppress(Exception):
                rclpy.shutdown(context=each)
    finally:
        watchdog.cancel()


def destroy_entities(executor: Any, nodes: Any) -> None:
    """Shut the executor down and destroy the node(s), each step even if the one before failed; the
    context (the participant) is left as it is."""
    with contextlib.suppress(Exception):
        if executor is not None:
            executor.shutdown()
    for node in nodes if isinstance(nodes, (list, tuple)) else [nodes]:
        with contextlib.suppress(Exception):
            if node is not None:
                node.destroy_node()
