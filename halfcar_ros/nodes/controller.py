"""controller node: the composite / conventional adaptive backstepping law, skyhook, or passive.

``ros2 run halfcar_ros controller --ros-args --params-file config/halfcar.yaml -p controller.algorithm:=composite``

Answers ``/halfcar/state`` k with ``/halfcar/command`` k (``t, k, u_f, u_r``, computed from state k)
and ``/halfcar/controller_state`` k (estimates, errors, references; in bursts of :data:`CS_BATCH`), from the core
``make_controller(params).step_values(state)``.  It waits on the states itself (``rcl_wait``, no
executor dispatch) and answers as soon as one arrives:

* lockstep: every state k < N, in order (the plant waits for command k);
* realtime: the newest state that has arrived (older ones not yet answered are ``states_skipped``);
  the states are read volatile and best effort, newest only (``latest_only_qos``), so a controller (re)started
  mid-run answers the current state at once instead of the writer's history.

No command is computed for the final state (k = N), as in the offline loop; the node then exits 0.
A realtime controller also ends when the plant's state publisher has gone, or when no state has
come for :data:`END_GRACE_S` past the time the run's last step was due (the plant steps on the
wall clock): over a link that loses or delays packets, state N and the plant's leaving can both
be lost, and the plant's lease runs out only after 20 s.  A realtime controller that hears nothing
of the plant's, not even its latched announcement, 5 s after matching its state writer starts again
on a new participant (:mod:`~halfcar_ros.nodes.peer_probe`).  In realtime its gains and T_r may be
changed while it runs (``ros2 param set``; :mod:`~halfcar_ros.nodes.live_params`): a change takes
effect from the next state it answers.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from rclpy.subscription import Subscription
from std_msgs.msg import String

from halfcar_ros.core.controllers import make_controller
from halfcar_ros.nodes import hop_trace
from halfcar_ros.nodes.base import HalfcarNode
from halfcar_ros.nodes.live_params import LiveParameters
from halfcar_ros.nodes.names import PLANT
from halfcar_ros.nodes.peer_probe import PROBE_DEPTH, PeerProbe
from halfcar_ros.nodes.qos import latched_qos, latest_only_qos
from halfcar_ros.nodes.runner import run_node
from halfcar_ros.topics import COMMAND, CONTROLLER_STATE, PARAMETERS_TOPIC, STATE

Row = tuple[float, ...]
#: How often the controller looks whether the plant is still there, with no state arriving [s].
WAIT_S = 0.05
#: ``/halfcar/controller_state`` rows go out this many at a time (nothing waits for them; a burst
#: costs the recorder one wake-up instead of one per row).  The command goes out at once.
CS_BATCH = 10
#: realtime: how long past the run's last step (due by the last state's arrival) the controller waits for more [s].
END_GRACE_S = 1.0


class ControllerNode(HalfcarNode):
    """Answers ``/halfcar/state`` k with ``/halfcar/command`` k and ``/halfcar/controller_state`` k."""

    NODE_NAME = "controller"
    ANNOUNCES_PARAMETERS = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.algorithm = self.params.controller.algorithm
        self.controller = make_controller(self.params)
        self.cmd_pub = self.publisher(COMMAND.name)
        self.cs_pub = self.publisher(CONTROLLER_STATE.name)
        self.sub = self.polled_subscription(STATE, self.on_state, values=True, qos=self.state_qos())
        self.pending: Row | None = None
        self.cs_rows: list[Sequence[float]] = []
        self.steps_done = 0
        self.states_skipped = 0
        self.compute_s = 0.0
        self.publish_s = 0.0
        self.last_k = -1
        self.plant_seen = False
        self.last_state_at: float | None = None
        self.live = LiveParameters(self, self.controller.retune)
        #: realtime: whether the plant's data reaches this participant (its announcement; None once a state has)
        self.probe: PeerProbe | None = None
        if not self.lockstep:
            self.probe = PeerProbe(self.untaken_reader(String, PARAMETERS_TOPIC, latched_qos(PROBE_DEPTH)), PLANT)

    def state_qos(self) -> Any:
        return self.qos if self.lockstep else latest_only_qos()

    # -- the loop's hooks --------------------------------------------------------------------
    def wait_inputs(self) -> Sequence[Subscription]:
        return () if self.done else (self.sub.subscription,)

    def wait_timeout_s(self) -> float:
        return WAIT_S

    def on_wake(self) -> None:
        if self.done:
            return
        hop_trace.mark("controller_woke", self.last_k + 1)
        self.sub.poll()  # lockstep: answers each state as it is taken; realtime: keeps the newest
        if self.pending is not None:
            row, self.pending = self.pending, None
            self.process(row)
        elif not self.lockstep:
            self.watch_plant()

    # -- states ------------------------------------------------------------------------------
    def on_state(self, row: Row) -> None:
        if self.done or self.accept_index(STATE, row) is None:
            return
        if self.lockstep:
            self.process(row)
            return
        if self.pending is not None:
            self.states_skipped += 1
        self.pending = row

    def process(self, row: Row) -> None:
        k = int(row[1])
        hop_trace.mark("controller_state_taken", k)
        self.probe = None  # the plant's data arrives
        self.last_k = k
        self.last_state_at = time.monotonic()
        if k >= self.n_steps:
            self.finish()
            return
        if self.live.pending is not None:
            self.live.apply(row[0], k)  # at the step boundary: this command is the first with the change
        started = time.perf_counter()
        u_f, u_r, cs_row = self.controller.step_values(row)
        stepped = time.perf_counter()
        hop_trace.mark("controller_command_publish", k)
        self.cmd_pub.publish_values((row[0], row[1], u_f, u_r))
        hop_trace.mark("controller_command_published", k)
        self.cs_rows.append(cs_row)
        if len(self.cs_rows) >= (1 if self.shares_loop else CS_BATCH):
            self.flush_cs()
        done = time.perf_counter()
        self.compute_s += stepped - started
        self.publish_s += done - stepped
        self.counters.msgs_out += 2
        self.steps_done += 1

    def flush_cs(self) -> None:
        """Publish the controller-state rows held back (see :data:`CS_BATCH`)."""
        rows, self.cs_rows = self.cs_rows, []
        for cs_row in rows:
            self.cs_pub.publish_values(cs_row)

    def finish(self) -> None:
        self.flush_cs()
        super().finish()

    def watch_plant(self) -> None:
        """realtime: end once the plant's state publisher has gone, or no state came past the run's end."""
        publishers = self.sub.get_publisher_count()
        if self.probe is not None and self.probe.deaf(publishers > 0, time.monotonic()):
            self.request_rejoin(
                f"the plant's {STATE.name} writer has been matched for {self.probe.timeout_s:g} s and nothing of "
                "the plant's has arrived, not even its latched announcement (a shared-memory port left by a "
                "killed process; doc/faults.md)"
            )
            self.probe = None
            if self.done:
                return
        if publishers:
            self.plant_seen = True
        elif self.plant_seen:
            self.log("info", f"the plant's {STATE.name} publisher has gone after step {self.last_k}; exiting")
            self.finish()
            return
        if self.last_state_at is not None:
            due = self.last_state_at + (self.n_steps - self.last_k) * self.params.sim.dt + END_GRACE_S
            if time.monotonic() > due:
                self.log("info", f"no state for {END_GRACE_S:g} s past the run's end after step {self.last_k}; exiting")
                self.finish()

    # -- reporting ---------------------------------------------------------------------------
    def announcement(self) -> dict[str, Any]:
        # the controller's own identity (analysis names the run by it): this package's built-in law
        return {"controller": self.params.controller.algorithm, "builtin": True}

    def startup_text(self) -> str:
        c = self.params.controller
        return (
            super().startup_text() + f"; algorithm {self.algorithm}, regression {c.regression}, "
            f"k = ({c.k_1:g}, {c.k_2:g}, {c.k_3:g}, {c.k_4:g}), M_hat_0 {c.M_hat_0:g} kg, I_hat_0 {c.I_hat_0:g} kg m^2"
        )

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = super().summary()
        out["algorithm"] = self.algorithm
        out["steps_done"] = self.steps_done
        out["states_skipped"] = self.states_skipped
        out["compute_us_mean"] = 1e6 * self.compute_s / self.steps_done if self.steps_done else 0.0
        out["publish_us_mean"] = 1e6 * self.publish_s / self.steps_done if self.steps_done else 0.0
        out["M_hat"] = float(self.controller.M_hat)
        out["I_hat"] = float(self.controller.I_hat)
        out["parameter_changes"] = list(self.live.applied)
        return out

    def summary_keys(self) -> tuple[str, ...]:
        return ("algorithm", "states_skipped", "compute_us_mean", "publish_us_mean", "M_hat", "I_hat")


def main(argv: Sequence[str] | None = None) -> None:
    sys.exit(run_node(ControllerNode.NODE_NAME, ControllerNode, argv, __doc__ or ""))


if __name__ == "__main__":
    main()
