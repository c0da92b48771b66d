"""ament_python package definition for halfcar_ros (built with colcon)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "halfcar_ros"

EXECUTABLES = {
    # offline and tooling
    "simulate": "halfcar_ros.cli.simulate:main",
    "run_graph": "halfcar_ros.cli.run_graph:main",
    "analyze": "halfcar_ros.cli.analyze:main",
    "bag_repair": "halfcar_ros.cli.bag_repair:main",
    "sweep": "halfcar_ros.cli.sweep:main",
    # nodes
    "road_profile": "halfcar_ros.nodes.road_profile:main",
    "plant_simulator": "halfcar_ros.nodes.plant_simulator:main",
    "controller": "halfcar_ros.nodes.controller:main",
    "power_monitor": "halfcar_ros.nodes.power_monitor:main",
    "graph_container": "halfcar_ros.nodes.graph_container:main",
    "rig_container": "halfcar_ros.nodes.graph_container:rig_main",
    "recorder": "halfcar_ros.nodes.recorder:main",
    "bag_player": "halfcar_ros.nodes.bag_player:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["py.typed", "nodes/fastdds_profiles.xml", "nodes/fastdds_profiles_udp.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
        ("share/" + PACKAGE + "/config/roads", glob("config/roads/*.csv")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="halfcar_ros maintainers",
    maintainer_email="halfcar_ros@example.org",
    description="Half-car active suspension HIL experiments on ROS 2 (composite adaptive backstepping).",
    license="Apache-2.0",
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
