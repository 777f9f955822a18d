"""Figures and tables drawn from terrains, routes and saved results (SPEC §8).

Every drawing function takes a matplotlib ``Axes`` and plain data; figures are built with
``matplotlib.figure.Figure`` (Agg canvas), never through pyplot's global state.
"""
