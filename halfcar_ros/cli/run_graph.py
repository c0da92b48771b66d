"""run_graph: run the node graph, every node its own process, exactly as ``ros2 run`` starts it.

``run_graph --params config/halfcar.yaml --controller composite --mode lockstep --duration 5 --out DIR``
``run_graph --params config/halfcar.yaml --controller external:my_controller --out DIR`` (your own controller)

Plan (:mod:`halfcar_ros.graph.plan`: every input checked, one line and exit 2 on bad input, before
any process starts), run (:mod:`halfcar_ros.graph.run`: launch, supervise, stop), report
(``DIR/summary.json``, :mod:`halfcar_ros.graph.summary`).  ``DIR`` gets the bag (``--record``, the
default when the recorder is installed) and ``logs/``: each node's log, summary and events,
``summary.json`` and ``params.yaml``.  See doc/running.md.
"""

from __future__ import annotations

import argparse

from halfcar_ros.cli.common import OneLineParser, run_main
from halfcar_ros.core.params import ALGORITHMS, MODES
from halfcar_ros.graph.dds_env import DISCOVERY_CHOICES
from halfcar_ros.graph.external import controller_option
from halfcar_ros.graph.plan import make_plan
from halfcar_ros.graph.run import Run


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="run_graph", description="Run the halfcar_ros node graph, one process per node, as ros2 run starts them."
    )
    parser.add_argument("--params", required=True, help="ROS 2 params file (e.g. config/halfcar.yaml)")
    parser.add_argument(
        "--controller",
        type=controller_option,
        metavar="{" + ",".join(ALGORITHMS) + ",external[:NAME]}",
        help="controller.algorithm (default: the params file's); external: start no controller and wait (at most "
        "--timeout) for your own, the node NAME if given, to match /halfcar/state and /halfcar/command "
        "(doc/external-controller.md)",
    )
    parser.add_argument("--mode", choices=MODES, help="sim.mode (default: the params file's)")
    parser.add_argument("--duration", type=float, help="sim.duration [s] (default: the params file's)")
    parser.add_argument("--out", required=True, help="output folder (must not exist)")
    parser.add_argument(
        "--domain-id",
        type=int,
        help="ROS_DOMAIN_ID of the run (default: $HALFCAR_DOMAIN_ID, else from the pid, 50..99; an exported "
        "ROS_DOMAIN_ID is not used: every run gets its own)",
    )
    parser.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="[NODE:]NAME:=VALUE",
        help="parameter override for every node, or with NODE: for that node only (e.g. "
        "plant_simulator:clock_publish_every:=1); repeatable",
    )
    parser.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="start the recorder (default: if installed)",
    )
    parser.add_argument(
        "--extra-subscribers",
        type=int,
        default=0,
        help="further /halfcar/state subscribers the plant waits for before step 0 (e.g. a test's observer)",
    )
    parser.add_argument(
        "--fifo-priority",
        type=int,
        default=None,
        help="run the plant and the controller under SCHED_FIFO at this priority (0: off; default: every "
        "node's own: in realtime where permitted plant 50, controller 49, road 45, power 44, recorder 43)",
    )
    parser.add_argument(
        "--kill",
        action="append",
        default=[],
        metavar="NODE@SECONDS",
        help="fault injection: SIGKILL NODE this long after the plant started stepping (repeatable)",
    )
    parser.add_argument(
        "--restart",
        action="append",
        default=[],
        metavar="NODE@SECONDS",
        help="fault injection: start NODE again (after a --kill) this long after the plant started (repeatable)",
    )
    parser.add_argument(
        "--stall-probe",
        action="store_true",
        help="realtime: run a SCHED_FIFO 99 stall probe on every CPU and say which of the plant's deadline "
        "misses coincided with a machine stall (summary.json: machine_stalls)",
    )
    add_two_host_options(parser)
    parser.add_argument(
        "--timeout",
        type=float,
        help="wall-clock limit of the whole run [s] (external controller: of the wait for it, then of the run)",
    )
    parser.add_argument(
        "--composed",
        action="store_true",
        help="road_profile, plant_simulator, controller and power_monitor as one process on one loop "
        "(graph_container; the recorder stays its own process); with --two-hosts or an external controller the "
        "rig's three (rig_container), the controller apart",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    return parser


def add_two_host_options(parser: argparse.ArgumentParser) -> None:
    """``--two-hosts`` and the link's options (doc/two-hosts.md)."""
    parser.add_argument(
        "--two-hosts",
        action="store_true",
        help="the rig (plant, road, power monitor, recorder) and the controller in two network namespaces "
        "joined by a veth pair, DDS over UDP only (root; doc/two-hosts.md)",
    )
    parser.add_argument(
        "--discovery",
        choices=DISCOVERY_CHOICES,
        help="--two-hosts: subnet multicast discovery (default) or static peers as well",
    )
    parser.add_argument(
        "--link-loss", metavar="PCT", help="--two-hosts: drop PCT %% of the UDP packets both ways, the whole run"
    )
    parser.add_argument(
        "--link-partition",
        metavar="T0:T1",
        help="--two-hosts: drop every packet from T0 to T1 seconds after the plant started",
    )
    parser.add_argument(
        "--link-rate", metavar="RATE", help="--two-hosts: limit each direction to RATE (tc units, e.g. 2mbit), tbf"
    )


def main_impl(argv: list[str] | None = None) -> int:
    plan = make_plan(build_parser().parse_args(argv))
    return Run(plan).execute()


def main(argv: list[str] | None = None) -> None:
    run_main(main_impl, argv)


if __name__ == "__main__":
    main()
