"""Preloaded by the local pool's forkserver (:func:`cartpole_mj.sweep.execute.local_pool`).

Imported once in the forkserver, before it forks any worker: it imports every module a chunk needs
(the batch engine is otherwise imported lazily by the first chunk) and runs one tiny chunk through
both engines and encodes its part, so the lazy imports (pyarrow imports pandas on its first table
from Python rows: 0.3 s), the model-field probe of the batch engine and the default design are done
once and inherited by every worker instead of being paid inside each worker's first chunk. Then the
collector's generations are frozen (:func:`gc.freeze`), so a worker's garbage collections do not
walk, and copy, the pages it shares with the forkserver. The forkserver is started with one BLAS
thread (``SINGLE_THREAD_ENV``), so numpy is imported here with that setting. A worker forked from a
forkserver without this preload imports this module in its initializer: the warm-up then runs once
in that worker (:func:`cartpole_mj.sweep.execute.local_pool`).
"""

from __future__ import annotations

import contextlib
import gc
import os

from cartpole_mj.sweep import runner
from cartpole_mj.sweep.spec import parse_spec
from cartpole_mj.sweep.store import encode_part

__all__ = ["WARMED", "WARMED_IN", "warm_up"]

WARMED = False
"""Whether :func:`warm_up` ran at import (the forkserver ignores an ``ImportError`` in a preload module,
so ``tests/sweep/test_worker.py`` imports this module in a fresh interpreter and checks this flag)."""
WARMED_IN: int | None = None
"""The pid of the process the warm-up ran in (the forkserver's, in a worker forked from it)."""


def warm_up() -> None:
    """Run a 16-run chunk of two control periods through the batch and the loop engine, encode its part."""
    spec = parse_spec({"sweep": {"name": "warm-up", "batch_size": runner.BATCH_MIN},
                       "base": {"duration": 0.002},
                       "sample": {"n": runner.BATCH_MIN, "m_p": {"uniform": [0.1, 0.3]}}},
                      "warm-up")
    scenarios = spec.scenarios()
    rows = runner.run_chunk(scenarios, "batch")
    runner.run_chunk(scenarios[:1], "loop")
    encode_part(rows, "warm-up", 0)


# an optimisation only: if it fails, each worker warms up in its first chunk instead
with contextlib.suppress(Exception):
    warm_up()
    WARMED, WARMED_IN = True, os.getpid()
gc.collect()
gc.freeze()  # what exists now is shared with every forked worker: keep it out of their collections
