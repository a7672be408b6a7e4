"""Layer 6, simulation: the one loop, its trajectory and metrics.

:mod:`.loop` (``run_loop``: every plant, floats or ``(B,)`` arrays), :mod:`.trajectory` (columns,
streaming Parquet writer), :mod:`.metrics` (the verdict of a run). Imports the layers below
(plants, blocks, laws, core) and never names a law: the scheme is passed in.
"""
