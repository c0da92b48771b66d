"""rosbag2 (metadata.yaml version 9) + MCAP bags: writing, fast loading into numpy, crash repair.

* :class:`~halfcar_ros.bag.writer.BagWriter` -- write a bag (flushed every ``flush_interval``).
* :func:`~halfcar_ros.bag.reader.load_bag` -- every topic as ``{field: array}`` from the layout labels.
* :func:`~halfcar_ros.bag.stream.iter_raw_messages` -- (topic, time, CDR bytes) for a player.
* :func:`~halfcar_ros.bag.repair.repair_bag` -- complete a recording cut short (``bag_repair``).
* :func:`~halfcar_ros.bag.record.write_run` -- record an offline run (``simulate``).
* :mod:`~halfcar_ros.bag.metadata` -- QoS profiles, ``custom_data`` keys, metadata.yaml format.
"""

from halfcar_ros.bag.metadata import QosProfile, run_custom_data
from halfcar_ros.bag.reader import Bag, load_bag
from halfcar_ros.bag.repair import repair_bag
from halfcar_ros.bag.stream import iter_raw_messages
from halfcar_ros.bag.writer import BagError, BagWriter, check_output_dir

__all__ = [
    "Bag",
    "BagError",
    "BagWriter",
    "QosProfile",
    "check_output_dir",
    "iter_raw_messages",
    "load_bag",
    "repair_bag",
    "run_custom_data",
]
