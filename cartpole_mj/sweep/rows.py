"""The public way to get a sweep's rows into a study: read them, or compute them with a measurement.

* :func:`load_columns` reads a finished sweep directory (``run_sweep``'s ``out``) as numpy columns,
  sorted by ``run_id`` (``cartpole_mj.results.load`` gives the same rows as a DataFrame);
* :func:`measure_rows` runs a spec in this process, chunk by chunk with the batch engine, and adds
  ``measure(trajectory)`` to each row: a study that needs more than the row metrics (an oscillation
  amplitude, a certificate term) without keeping every trajectory.

Studies in ``experiments/`` use these instead of the store or the chunk runner.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

from cartpole_mj.sweep.runner import run_chunk
from cartpole_mj.sweep.spec import SweepSpec

__all__ = ["load_columns", "measure_rows"]


def load_columns(out: str | Path) -> dict[str, np.ndarray]:
    """The rows of the finished sweep in ``out`` (``out/results.parquet``) as numpy columns.

    Raises
    ------
    FileNotFoundError
        ``out`` holds no finished sweep.
    """
    path = Path(out) / "results.parquet"
    if not path.is_file():
        raise FileNotFoundError(f"{out}: no results.parquet (run the sweep first: cartpole-mj sweep)")
    table = pq.read_table(path)
    table = table.take(pc.sort_indices(table, sort_keys=[("run_id", "ascending")]))
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


def measure_rows(spec: SweepSpec, measure: Callable[[Any], dict[str, Any]],
                 engine: str = "batch") -> list[dict[str, Any]]:
    """Rows of ``spec`` (every scenario, in ``run_id`` order), each with ``measure(trajectory)`` added.

    Runs in this process, chunk by chunk (``engine`` as the sweep's: ``"batch"`` or ``"loop"``); a
    failed run keeps its row with ``error`` set and gets no measurement. Nothing is written.
    """
    scen = spec.scenarios()
    rows: list[dict[str, Any]] = []
    for chunk in sorted({s.chunk for s in scen}):
        trajs: dict[int, Any] = {}
        part = run_chunk([s for s in scen if s.chunk == chunk], engine, trajectories=trajs)
        for r in part:
            tr = trajs.get(r["run_id"])
            r.update(measure(tr) if tr is not None else {})
        rows += part
    return rows
