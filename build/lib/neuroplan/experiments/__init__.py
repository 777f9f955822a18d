"""Experiments: cases of a grid or sweep -> an executor -> run folders (``driver``), the
executors (``executors``: process, serial, dask) and parameter sweeps (``sweep``)."""
