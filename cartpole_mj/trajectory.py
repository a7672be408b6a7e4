"""Recorded trajectories: a chunked recorder for the loop and a column container with save/load.

Row ``k`` holds the state measured at ``t_k``, the command held over ``[t_k, t_k + Ts)`` and the
actuator force during that period. Energies (``E`` (4.4), ``Ebar`` (4.5)) and storages (``U`` (4.7),
``Hd`` of the stabiliser) are computed once, vectorised, after the run (:func:`with_energies`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DERIVED", "RECORDED", "Recorder", "Trajectory"]

RECORDED = ("t", "theta", "x_c", "theta_dot", "x_c_dot", "v", "v_bar", "force", "mode", "status",
            "x_c_ref")
"""Columns the loop records each period (``v_bar`` is the command held at the plant)."""
DERIVED = ("theta_wrapped", "E", "Ebar", "U", "Hd")
"""Columns computed after the run."""


class Recorder:
    """Collects rows as tuples and packs them into numpy blocks of ``chunk`` rows.

    Memory per row is 8 bytes a column once packed; at most ``chunk`` rows are held as Python tuples.
    ``sink`` (optional) receives each packed block (``dict`` of column arrays), e.g. a streaming logger.
    """

    __slots__ = ("_blocks", "_rows", "chunk", "keep", "sink")

    def __init__(self, chunk: int = 8192, sink: Any = None, keep: bool = True) -> None:
        self._rows: list[tuple[float, ...]] = []
        self._blocks: list[np.ndarray] = []
        self.chunk = chunk
        self.sink = sink
        self.keep = keep

    def append(self, row: tuple[float, ...]) -> None:
        """Add one row in :data:`RECORDED` order."""
        self._rows.append(row)
        if len(self._rows) >= self.chunk:
            self.flush()

    def flush(self) -> None:
        """Pack the pending rows."""
        if not self._rows:
            return
        block = np.array(self._rows, dtype=float)
        self._rows.clear()
        if self.sink is not None:
            self.sink({name: block[:, i] for i, name in enumerate(RECORDED)})
        if self.keep:
            self._blocks.append(block)

    def columns(self) -> dict[str, np.ndarray]:
        """All kept rows as columns."""
        self.flush()
        data = np.concatenate(self._blocks) if self._blocks else np.empty((0, len(RECORDED)))
        return {name: np.ascontiguousarray(data[:, i]) for i, name in enumerate(RECORDED)}


@dataclass
class Trajectory:
    """Columns of a run (numpy arrays of equal length) plus metadata (JSON-serialisable)."""

    columns: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["t"])

    def save(self, path: str | Path) -> Path:
        """Write ``.parquet`` (pyarrow, metadata in the schema) or ``.npz`` by the suffix."""
        path = Path(path)
        if path.suffix == ".parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.table(self.columns)
            table = table.replace_schema_metadata({"cartpole_mj": json.dumps(self.meta)})
            pq.write_table(table, path)
        elif path.suffix == ".npz":
            np.savez_compressed(path, **self.columns, __meta__=np.array(json.dumps(self.meta)))
        else:
            raise ValueError(f"trajectory file must end in .parquet or .npz, got {path.name!r}")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`save`."""
        path = Path(path)
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            raw = (table.schema.metadata or {}).get(b"cartpole_mj", b"{}")
            cols = {name: table.column(name).to_numpy() for name in table.column_names}
            return cls(cols, json.loads(raw))
        with np.load(path) as data:
            cols = {k: data[k] for k in data.files if k != "__meta__"}
            meta = json.loads(str(data["__meta__"])) if "__meta__" in data.files else {}
        return cls(cols, meta)
