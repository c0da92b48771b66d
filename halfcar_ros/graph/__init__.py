"""Running the node graph as processes (``run_graph``): plan, launch, supervise, report."""
