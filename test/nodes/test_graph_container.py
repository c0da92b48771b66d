"""graph_container and rig_container run the node classes of the graph's names, the plant created last."""

from __future__ import annotations

from halfcar_ros.nodes import graph_container, names


def test_the_containers_run_the_graphs_nodes_and_the_rigs() -> None:
    assert sorted(graph_container.NODES) == sorted(names.GRAPH_NODES)
    assert sorted(graph_container.RIG_NODES) == sorted(names.RIG_NODES)
    assert names.CONTROLLER in names.GRAPH_NODES and names.CONTROLLER not in names.RIG_NODES
    for nodes in (graph_container.NODES, graph_container.RIG_NODES):
        assert all(cls.NODE_NAME == name for name, cls in nodes.items())
        assert list(nodes)[-1] == "plant_simulator"  # it waits for its readers, so it comes last
