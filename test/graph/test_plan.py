"""Which processes a run starts and what each runs (``RunPlan.processes``), for every form."""

from __future__ import annotations

import pytest

from halfcar_ros.graph.plan import CONTAINER, NODES, RIG_CONTAINER, RIG_NODES, processes


@pytest.mark.parametrize(
    ("composed", "external", "two_hosts", "expected"),
    [
        (False, False, False, [(n, (n,)) for n in NODES]),
        (False, True, False, [(n, (n,)) for n in RIG_NODES]),
        (False, False, True, [(n, (n,)) for n in NODES]),
        (True, False, False, [(CONTAINER, NODES)]),
        # the controller on another host or the user's: the rig's three as one process
        (True, False, True, [("controller", ("controller",)), (RIG_CONTAINER, RIG_NODES)]),
        (True, True, False, [(RIG_CONTAINER, RIG_NODES)]),
    ],
)
def test_processes(
    composed: bool, external: bool, two_hosts: bool, expected: list[tuple[str, tuple[str, ...]]]
) -> None:
    assert processes(composed, external, two_hosts) == expected


def test_every_node_runs_once_and_the_plant_last() -> None:
    for composed in (False, True):
        for two_hosts in (False, True):
            found = [node for _, hosts in processes(composed, False, two_hosts) for node in hosts]
            assert sorted(found) == sorted(NODES) and found[-1] == "plant_simulator"
