"""Live parameter changes on a running node: ``ros2 param set /controller controller.k_1 12.0`` in a realtime run.

rclpy calls :meth:`LiveParameters.on_set` from the node's executor, which the node's loop gives a
turn only between two wakes (:mod:`~halfcar_ros.nodes.wait_loop`), never in the middle of a
command.  A change is validated as a params file is (:func:`~halfcar_ros.core.params.live_change`):
a rejection is that one-line reason in the ``SetParametersResult`` and nothing changes.  An accepted
change is queued and taken by the node at its next step, before it computes that step's command
(:meth:`LiveParameters.apply`): each changed name is then one ``parameter_changed`` status event
with the old and the new value and the ``t``, ``k`` of the first command computed with it.

Lockstep runs refuse every change (:data:`LOCKSTEP_REASON`): a lockstep run is reproducible from
its params file alone.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from halfcar_ros.core.params import LIVE_PARAMETERS, ParamError, Params, live_change
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.local_params import LIVE_BY_NODE
from halfcar_ros.nodes.reports import PARAMETER_CHANGED

#: The reason a lockstep node gives for refusing a change.
LOCKSTEP_REASON = "lockstep runs are reproducible: give it in the params file"
#: Who asked, in a rejection's text.
SOURCE = "ros2 param set"


class LiveParameters:
    """The node's live parameters: validated on set, taken at a step boundary, each change an event.

    ``on_change(params)`` is the node's own part (the controller retunes its law); it is called
    with the new parameters from :meth:`apply`, before the node's ``params`` are replaced.
    """

    def __init__(self, node: HalfcarNode, on_change: Callable[[Params], None]) -> None:
        self.node = node
        self.on_change = on_change
        self.names = frozenset(LIVE_BY_NODE.get(node.NODE_NAME, ()))
        #: the parameters to take at the next step (accepted changes not yet in effect)
        self.pending: Params | None = None
        #: the changes that took effect: ``{name, old, new, t, k}``
        self.applied: list[dict[str, Any]] = []
        node.add_on_set_parameters_callback(self.on_set)

    def on_set(self, parameters: Sequence[Parameter]) -> SetParametersResult:
        """rclpy's set-parameters callback: accept (queue) or refuse with the reason."""
        changes = {p.name: p.value for p in parameters if p.name in self.names}
        if not changes:
            return SetParametersResult(successful=True)  # rclpy's own (use_sim_time); the rest is read-only
        if self.node.lockstep:
            return SetParametersResult(successful=False, reason=LOCKSTEP_REASON)
        try:
            new = live_change(self.pending or self.node.params, changes, SOURCE)
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.pending = new
        return SetParametersResult(successful=True)

    def apply(self, t: float, k: int) -> None:
        """Take the queued change now, before the command of step ``k`` (time ``t``) is computed."""
        new, self.pending = self.pending, None
        if new is None:
            return
        old = self.node.params
        self.on_change(new)
        self.node.params = new
        before, after = old.flat(), new.flat()
        for name in LIVE_PARAMETERS:
            if before[name] == after[name]:
                continue
            change = {"name": name, "old": before[name], "new": after[name], "t": t, "k": k}
            self.applied.append(change)
            self.node.status(PARAMETER_CHANGED, **change)
            text = f"parameter {name}: {before[name]!r} -> {after[name]!r} from step {k} (t = {t:.4f} s)"
            self.node.log("info", text)
