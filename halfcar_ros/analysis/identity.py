"""Who controlled a recorded run: the label analysis gives it, from what the bag itself says.

The rules (doc/external-controller.md, "How analysis names a run"), first match wins:

1. An offline bag (``custom_data`` mode ``offline``: written by ``simulate``, which ran the law
   itself): that built-in law.
2. The controller's own announcement on ``/halfcar/parameters`` (``role: controller``), from a node
   the recorder saw publishing ``/halfcar/command`` (where the bag records them):

   * halfcar_ros's controller node (``"builtin": true``; in a bag without the publishers' record,
     any announcement of its format, the only one those versions knew): its law, e.g. ``composite``;
   * any other announcer: ``external:<its "controller" label>`` (or ``external:<node name>``).
3. No controller announcement: the recorded publishers of ``/halfcar/command``,
   ``external:<node name>`` (several: joined by ``+``).
4. Neither: ``unknown``, with a note.  The recorder's own ``custom_data`` controller (its params
   file's ``controller.algorithm``) is never taken for the controller: it only says what the
   recorder was told.

A built-in label therefore only ever comes from the built-in controller's own word, and a run
commanded by anything else (as well, or instead) is never named after a built-in law.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from halfcar_ros.core.params import ALGORITHMS, Params

UNKNOWN = "unknown"
EXTERNAL_PREFIX = "external:"


@dataclass(frozen=True)
class Announcement:
    """One node's message on ``/halfcar/parameters``: who, in which role, its fields, its parameters if any."""

    node: str
    role: str
    body: dict[str, Any]
    params: Params | None

    @property
    def builtin(self) -> bool:
        return self.body.get("builtin") is True


@dataclass
class Identity:
    """The controller of a run: its label, whether it is a built-in law, and how that was decided."""

    label: str
    builtin: bool
    notes: list[str] = field(default_factory=list)
    #: the announcement whose ``controller.*`` parameters are the controller's (None: no such announcement)
    announcement: Announcement | None = None


def is_builtin(label: str) -> bool:
    """Whether a run label names one of this package's laws (not ``external:...`` or ``unknown``)."""
    return label in ALGORITHMS


def _external_name(a: Announcement) -> str:
    label = a.body.get("controller")
    return label.strip() if isinstance(label, str) and label.strip() else a.node


def identify(
    announcements: Sequence[Announcement],
    publishers: Sequence[dict[str, str]] | None,
    mode: str,
    recorded_controller: str,
) -> Identity:
    """The run's :class:`Identity` (rules in the module docstring).

    ``publishers``: the nodes the recorder saw on ``/halfcar/command`` (None: the bag has no such
    record); ``mode`` and ``recorded_controller``: the bag's ``custom_data`` mode and controller.
    """
    if mode == "offline" and is_builtin(recorded_controller):
        return Identity(recorded_controller, True)
    controllers = [a for a in announcements if a.role == "controller"]
    names = None if publishers is None else {p["node"] for p in publishers}
    commanding = [a for a in controllers if names is None or a.node in names]
    notes = [
        f"{a.node} announced itself as the controller but was not seen publishing /halfcar/command; not counted"
        for a in controllers
        if a not in commanding
    ]
    builtin = [a for a in commanding if a.params is not None and (a.builtin or publishers is None)]
    external = [_external_name(a) for a in commanding if a not in builtin]
    announced = {a.node for a in controllers}
    external += [p["node"] for p in publishers or () if p["node"] not in announced]
    if external:
        label = EXTERNAL_PREFIX + "+".join(dict.fromkeys(external))
        notes += [f"{a.node} ({_law(a)}) published /halfcar/command too" for a in builtin]
        if not commanding:
            notes.append(
                "the controller announced nothing on /halfcar/parameters: named after the node that published "
                "/halfcar/command"
            )
        return Identity(label, False, notes, next((a for a in commanding if a not in builtin), None))
    if builtin:
        laws = list(dict.fromkeys(_law(a) for a in builtin))
        if len(laws) > 1:
            notes.append(f"several built-in controllers announced ({', '.join(laws)}); named after the first")
        return Identity(laws[0], True, notes, builtin[0])
    if publishers is None:
        why = "the bag records neither a controller's announcement nor the publishers of /halfcar/command"
    else:
        why = "no controller announced itself and the recorder saw no publisher of /halfcar/command"
    hint = (
        f" (the recorder's params file says '{recorded_controller}', which is not evidence)"
        if recorded_controller
        else ""
    )
    return Identity(UNKNOWN, False, [*notes, f"controller unknown: {why}{hint}"])


def _law(a: Announcement) -> str:
    assert a.params is not None
    return a.params.controller.algorithm
