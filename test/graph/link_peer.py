"""A publisher or a subscriber for the link tests, started inside one namespace of a Link.

    python link_peer.py pub    # prints "matched" once a subscriber matched; then, per stdin line,
                               # "publish N": N more messages (numbered on) -> "published K";
                               # "acked": wait (60 s at most) until all are acknowledged -> "acked True|False"
    python link_peer.py sub    # prints "ready", then "got I" per message

Both end at the end of their input.  At the end the subscriber prints "shm_mapped True|False":
whether a Fast DDS shared-memory segment was mapped into it (the UDP-only profile maps none).
Messages are the state's size (26 doubles, the first one the number) on a RELIABLE topic.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

TOPIC = "/link_test"
QOS = QoSProfile(depth=5000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def publisher(node: object) -> None:
    pub = node.create_publisher(Float64MultiArray, TOPIC, QOS)  # type: ignore[attr-defined]
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    print("matched", flush=True)
    sent = 0
    message = Float64MultiArray()
    for line in sys.stdin:
        words = line.split()
        if words[:1] == ["publish"]:
            for _ in range(int(words[1])):
                message.data = [float(sent)] + [0.0] * 25
                pub.publish(message)
                sent += 1
            print(f"published {sent}", flush=True)
        elif words[:1] == ["acked"]:
            print(f"acked {pub.wait_for_all_acked(Duration(seconds=60))}", flush=True)


def subscriber(node: object, context: object) -> None:
    node.create_subscription(  # type: ignore[attr-defined]
        Float64MultiArray, TOPIC, lambda m: print(f"got {int(m.data[0])}", flush=True), QOS
    )
    ended = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), ended.set()), daemon=True).start()
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    print("ready", flush=True)
    while not ended.is_set():
        executor.spin_once(timeout_sec=0.05)
    mapped = "/dev/shm/fastrtps_" in Path("/proc/self/maps").read_text()
    print(f"shm_mapped {mapped}", flush=True)


def main() -> None:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f"link_{sys.argv[1]}", context=context)
    if sys.argv[1] == "pub":
        publisher(node)
    else:
        subscriber(node, context)
    node.destroy_node()
    rclpy.shutdown(context=context)


if __name__ == "__main__":
    main()
