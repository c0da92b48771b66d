"""``python -m halfcar_ros.bench``: :func:`halfcar_ros.bench.suite.main`."""

from halfcar_ros.bench.suite import main

main()
