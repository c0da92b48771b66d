"""The installed rclpy message class of a ROS type name (``pkg/msg/Type``), for the raw recorder and player."""

from __future__ import annotations

import importlib
from typing import Any


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type`` (ImportError / AttributeError / ValueError if not installed)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
