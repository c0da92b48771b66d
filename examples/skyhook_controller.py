#!/usr/bin/env python3
"""A skyhook controller for the halfcar_ros graph, written against doc/external-controller.md only.

    run_graph --params config/halfcar.yaml --controller external --out runs/mine     # in one shell
    ROS_DOMAIN_ID=<the run's> ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \\
        python3 examples/skyhook_controller.py --ros-args --params-file config/halfcar.yaml

A plain rclpy node that imports nothing of halfcar_ros, as a user's controller would.  It reads
the few parameters it needs from the run's params file (the geometry, the actuator limit, its gain
controller.c_sky, the timing), answers every state with the ideal skyhook force per corner,

    u_f = -c_sky (z_c_dot + a cos(phi) phi_dot),   u_r = -c_sky (z_c_dot - b cos(phi) phi_dot),

each limited to +-u_max, and announces itself on /halfcar/parameters (``-p announce:=false``: it
announces nothing).  Lockstep: every state k < N, in order; realtime: the newest state.  It exits
after state N, or once the plant's state publisher has gone.
"""

from __future__ import annotations

import json
import math
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

NAME = "skyhook_controller"
COMMAND_LABEL = "t,k,u_f,u_r"
PARAMETERS = {
    "vehicle.a": 1.6,
    "vehicle.b": 1.7,
    "vehicle.u_max": 3000.0,
    "controller.c_sky": 3000.0,
    "sim.mode": "lockstep",
    "sim.rate_hz": 1000.0,
    "sim.duration": 5.0,
    "announce": True,
}


def qos(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=durability
    )


class SkyhookController(Node):
    def __init__(self) -> None:
        super().__init__(NAME)
        p = {name: self.declare_parameter(name, default).value for name, default in PARAMETERS.items()}
        self.a, self.b = p["vehicle.a"], p["vehicle.b"]
        self.u_max, self.c_sky = p["vehicle.u_max"], p["controller.c_sky"]
        lockstep = p["sim.mode"] == "lockstep"
        self.last_k = round(p["sim.duration"] * p["sim.rate_hz"])  # N: state N gets no command
        self.done = False
        self.plant_seen = False
        self.looked = 0.0
        self.fields: dict[str, int] = {}
        # the plant's command reader is RELIABLE + TRANSIENT_LOCAL: a VOLATILE writer would not match it
        latched = qos(10, DurabilityPolicy.TRANSIENT_LOCAL)
        self.command_pub = self.create_publisher(Float64MultiArray, "/halfcar/command", latched)
        self.command = Float64MultiArray()
        self.command.layout.dim = [MultiArrayDimension(label=COMMAND_LABEL, size=4, stride=4)]
        # lockstep: every state, none missed; realtime: only the newest matters
        state_qos = qos(10, DurabilityPolicy.TRANSIENT_LOCAL) if lockstep else qos(1, DurabilityPolicy.VOLATILE)
        self.state_sub = self.create_subscription(Float64MultiArray, "/halfcar/state", self.on_state, state_qos)
        if p["announce"]:
            latched_1 = qos(1, DurabilityPolicy.TRANSIENT_LOCAL)
            announcement = self.create_publisher(String, "/halfcar/parameters", latched_1)
            body = {"node": self.get_name(), "role": "controller", "controller": "skyhook",
                    "settings": {"c_sky": self.c_sky}}  # fmt: skip
            announcement.publish(String(data=json.dumps(body)))

    def on_state(self, msg: Float64MultiArray) -> None:
        if not self.fields:  # the state's own layout label names its fields
            self.fields = {name: i for i, name in enumerate(msg.layout.dim[0].label.split(","))}
        s, f = msg.data, self.fields
        t, k = s[f["t"]], s[f["k"]]
        if k >= self.last_k:
            self.done = True  # state N: the run is over, no command
            return
        pitch_rate = math.cos(s[f["phi"]]) * s[f["phi_dot"]]
        u_f = self.limit(-self.c_sky * (s[f["z_c_dot"]] + self.a * pitch_rate))
        u_r = self.limit(-self.c_sky * (s[f["z_c_dot"]] - self.b * pitch_rate))
        self.command.data = [t, k, u_f, u_r]
        self.command_pub.publish(self.command)

    def limit(self, u: float) -> float:
        return max(-self.u_max, min(self.u_max, u))

    def plant_gone(self) -> bool:
        """True once the plant's /halfcar/state publisher was there and has gone (a realtime run may end
        before this node sees state N); looked at every 0.1 s."""
        now = time.monotonic()
        if now - self.looked < 0.1:
            return False
        self.looked = now
        if self.count_publishers("/halfcar/state"):
            self.plant_seen = True
            return False
        return self.plant_seen


def main() -> int:
    rclpy.init(args=sys.argv)
    node = SkyhookController()
    try:
        while rclpy.ok() and not node.done and not node.plant_gone():
            rclpy.spin_once(node, timeout_sec=0.1)
        node.command_pub.wait_for_all_acked(Duration(seconds=5.0))  # the last command reaches the recorder too
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
