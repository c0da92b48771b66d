"""The node graph as processes: where they run (one host, or two emulated ones) and how they are started."""
