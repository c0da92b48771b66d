"""Sweeps: grid files, sampling, execution on Dask, results, summary and figures (the ``sweep`` command)."""
