#!/usr/bin/env python3
"""Soak test of the node graph: ``python scripts/soak.py --minutes 10 --out runs/soak`` (see halfcar_ros/bench/soak.py).

Needs the package built with colcon and ``source install/setup.bash`` (it runs the installed
``run_graph``).  Exit code 0: every goal met; 1: a goal missed (see ``--out``/soak.md); 2: bad arguments.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from halfcar_ros.bench.soak import main

if __name__ == "__main__":
    main()
