"""halfcar_ros: half-car active suspension HIL experiments on ROS 2 Jazzy."""

__version__ = "0.1.0"
