"""Logging from a node's hot path in ~10 us instead of ~0.5 ms."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

_SEVERITY = {"debug": 10, "info": 20, "warning": 30, "error": 40, "fatal": 50}


def fast_logger(logger: Any) -> Callable[[str, str], None]:
    """``emit(severity, message)`` for an rclpy logger, through rcutils directly.

    ``RcutilsLogger.info()`` finds its caller with ``inspect.getframeinfo``, which reads the source
    file (about 0.5 ms, tens of ms on a cold cache): more than a 1 kHz loop's period.  This calls
    the rcutils function that ``RcutilsLogger.log`` ends in (console, ``/rosout``, log file, the
    logger's level applied) with a fixed caller.  Falls back to the logger's own methods if
    rclpy's internals differ.
    """
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation

        c_log = rclpy_implementation.rclpy_logging_rcutils_log
    except (ImportError, AttributeError):  # pragma: no cover - another rclpy
        c_log = None
    name = str(logger.name)

    def emit(severity: str, message: str) -> None:
        if c_log is None:
            getattr(logger, severity)(message)
        else:
            c_log(_SEVERITY[severity], name, message, "log", __file__, 0)

    return emit
