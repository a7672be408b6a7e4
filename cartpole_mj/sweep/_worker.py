"""Preloaded by the local pool's forkserver (:func:`cartpole_mj.sweep.execute.local_pool`).

Imported once in the forkserver, before it forks any worker: it imports every module a chunk needs
(the batch engine is otherwise imported lazily by the first chunk) and runs one tiny chunk through
both engines, so the lazy imports, the model-field probe of the batch engine and the default design
are done once and inherited by every worker instead of being paid inside each worker's first chunk.
The forkserver is started with one BLAS thread (``SINGLE_THREAD_ENV``), so numpy is imported here
with that setting.
"""

from __future__ import annotations

import contextlib

from cartpole_mj.sweep import runner
from cartpole_mj.sweep.spec import parse_spec

__all__ = ["WARMED", "warm_up"]

WARMED = False
"""Whether :func:`warm_up` ran at import (the forkserver ignores an ``ImportError`` in a preload module,
so ``tests/sweep/test_worker.py`` imports this module in a fresh interpreter and checks this flag)."""


def warm_up() -> None:
    """Run a 16-run chunk of two control periods through the batch and the loop engine."""
    spec = parse_spec({"sweep": {"name": "warm-up", "batch_size": runner.BATCH_MIN},
                       "base": {"duration": 0.002},
                       "sample": {"n": runner.BATCH_MIN, "m_p": {"uniform": [0.1, 0.3]}}},
                      "warm-up")
    scenarios = spec.scenarios()
    runner.run_chunk(scenarios, "batch")
    runner.run_chunk(scenarios[:1], "loop")


# an optimisation only: if it fails, each worker warms up in its first chunk instead
with contextlib.suppress(Exception):
    warm_up()
    WARMED = True
