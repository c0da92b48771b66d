"""Message definitions (ros2msg, with dependencies) and RIHS01 type hashes of any installed type.

For the two types this package records itself (``Float64MultiArray``, ``Clock``) the texts are the
constants of :mod:`halfcar_ros.topics` and the hashes those of :mod:`halfcar_ros.bag.metadata`, so
offline bags do not depend on a ROS installation.  Any other type (e.g. ``std_msgs/msg/String`` of
``/halfcar/status``, seen by the recorder) is looked up in the installed interface packages
(``<prefix>/share/<pkg>/msg/<Type>.msg`` and ``.json``, prefixes from ``AMENT_PREFIX_PATH`` and the
Python environment), and the full text is assembled the way rosbag2's
``LocalMessageDefinitionSource`` does: the type's ``.msg`` text, then for each dependency not seen
yet (sorted, depth first) ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"`` and its text.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from halfcar_ros.bag.metadata import MESSAGE_DEFINITIONS, TYPE_HASHES

_TYPENAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)
_DELIMITER = "=" * 80 + "\n"


def _prefixes() -> list[Path]:
    out = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    out.append(Path(sys.prefix))
    return out


def _find(pkg: str, name: str, ext: str) -> Path | None:
    for prefix in _prefixes():
        path = prefix / "share" / pkg / "msg" / f"{name}{ext}"
        if path.is_file():
            return path
    return None


def _split(msgtype: str) -> tuple[str, str]:
    m = _TYPENAME.match(msgtype)
    if m is None:
        raise LookupError(f"message type name {msgtype!r} is not pkg/msg/Type")
    return m.group(1), m.group(2)


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        typ = m.group(1)
        if typ in _PRIMITIVES:
            continue
        deps.add(typ if "/" in typ else f"{package}/{typ}")
    return sorted(deps)


@functools.lru_cache(maxsize=64)
def message_definition(msgtype: str) -> str:
    """The ros2msg text of ``msgtype`` with its dependencies; LookupError if it is not installed."""
    if msgtype in MESSAGE_DEFINITIONS:
        return MESSAGE_DEFINITIONS[msgtype]
    seen: set[str] = set()

    def text_of(typ: str, depth: int) -> str:
        if depth > 50:
            raise LookupError(f"definition of {msgtype} nests too deep")
        pkg, name = _split(typ)
        path = _find(pkg, name, ".msg")
        if path is None:
            raise LookupError(f"no installed .msg definition of {typ}")
        text = path.read_text(encoding="utf-8")
        result = text
        for dep in _dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                result += "\n" + _DELIMITER + f"MSG: {dep}\n" + text_of(dep, depth + 1)
        return result

    return text_of(msgtype, 0)


@functools.lru_cache(maxsize=64)
def type_hash(msgtype: str) -> str:
    """The RIHS01 hash of ``msgtype`` from its installed type description (empty if unknown)."""
    if msgtype in TYPE_HASHES:
        return TYPE_HASHES[msgtype]
    try:
        pkg, name = _split(msgtype)
    except LookupError:
        return ""
    path = _find(pkg, name, ".json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        return str(next(h["hash_string"] for h in hashes if h["type_name"] == msgtype))
    except (ValueError, KeyError, StopIteration):
        return ""
