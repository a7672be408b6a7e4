"""Recorded trajectories: a chunked recorder for the loop and a column container with save/load.

Row ``k`` holds the state measured at ``t_k``, the command held over ``[t_k, t_k + Ts)`` and the
actuator force during that period. Energies (``E`` (4.4), ``Ebar`` (4.5)) and storages (``U`` (4.7),
``Hd`` of the stabiliser) are computed once, vectorised, after the run (:func:`with_energies`).

Long runs stream instead: a ``Recorder(sink=ParquetTrajectoryWriter(path), keep=False)`` hands each
packed block to the writer, which adds the derived columns to the block, appends it to the Parquet
file as one row group and feeds the metrics
(:class:`~cartpole_mj.simulation.metrics.MetricsAccumulator`), so memory does not grow with the duration; the
file is the one :meth:`Trajectory.save` writes for the same run, written to a temporary name and
renamed when :meth:`ParquetTrajectoryWriter.finish` succeeds.
"""

from __future__ import annotations

import json
import os
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.schema.files import atomic_write

__all__ = ["DERIVED", "PARQUET_OPTIONS", "RECORDED", "ROW_BYTES_BLOCK", "ROW_BYTES_PENDING", "ROW_BYTES_WORK",
           "TRUE_STATE", "ParquetTrajectoryWriter", "Recorder", "Trajectory", "arrow_table",
           "streamed_memory_bound"]

META_KEY = "cartpole_mj"
"""Parquet schema-metadata key of a trajectory file's metadata (JSON)."""

RECORDED = ("t", "theta", "x_c", "theta_dot", "x_c_dot", "v", "v_bar", "force", "mode", "status",
            "x_c_ref")
"""Columns the loop records each period (``v_bar`` is the command held at the plant)."""
DERIVED = ("theta_wrapped", "E", "Ebar", "U", "Hd")
"""Columns computed after the run."""
TRUE_STATE = ("theta_true", "x_c_true", "theta_dot_true", "x_c_dot_true")
"""The plant's true state at ``t_k``, recorded after :data:`RECORDED` when the measurement is not the
state (a plant with ``true_state``: sensor noise, differenced rates, a measurement delay;
:func:`~cartpole_mj.simulation.loop.run_loop`). Absent otherwise: the measured columns are the state."""


PARQUET_OPTIONS: dict[str, Any] = {"use_dictionary": False}
"""Options of every trajectory file's Parquet writer (:meth:`Trajectory.save` and the streaming
:class:`ParquetTrajectoryWriter`: the same file either way). Plain encoding, not pyarrow's default
dictionary encoding: a trajectory's float columns have almost no repeated values, so the dictionary
is built and then dropped for every column; without it writing costs a quarter of the CPU (10 against
40-50 ms for the 30,000 rows of the default run) and the file is 16 % smaller (snappy still packs the
few-valued columns ``mode``, ``status``). The schema and the values are the same."""

ROW_BYTES_PENDING = len(RECORDED) * 32 + 136
"""Upper bound [bytes] of one row pending in a :class:`Recorder` as a Python tuple: its 11 values
(floats, at most 32 bytes each even as numpy scalars), the tuple (128 bytes with its GC header) and
the list slot (8)."""
ROW_BYTES_BLOCK = len(RECORDED) * 8
"""Bytes of one row of a packed block (float64 columns)."""
ROW_BYTES_WORK = 3 * (len(RECORDED) + len(DERIVED)) * 8
"""Upper bound [bytes] a row costs while its block is reduced: three float64 copies of all its
columns (the derived block, contiguous copies for Parquet, the energies' and the metrics' temporaries;
Parquet's own buffers are in pyarrow's pool)."""


def streamed_memory_bound(chunk: int, max_pending: int | None = None) -> int:
    """Bytes of traced memory that the rows of a streamed run can hold at once, whatever its duration
    and however the writer thread keeps up (``tracemalloc``; the plant, the scheme and the writer's own
    objects come on top as a constant).

    ``chunk`` rows pending as tuples, plus the packed blocks alive at once: with a
    :class:`ParquetTrajectoryWriter` of ``max_pending`` queued blocks, ``max_pending`` in its queue,
    one being written and one waiting in ``put`` (the loop is blocked then); with a synchronous sink
    (``max_pending = None``: :class:`~cartpole_mj.simulation.metrics.MetricsSink`) the one being reduced
    and the
    one being packed; and one block's working set while it is reduced.
    """
    blocks = 2 if max_pending is None else max(1, max_pending) + 2
    return chunk * (ROW_BYTES_PENDING + blocks * ROW_BYTES_BLOCK + ROW_BYTES_WORK)


def arrow_table(columns: dict[str, np.ndarray]) -> Any:
    """The ``pyarrow.Table`` of numpy ``columns`` (in their order), each numeric column wrapping its
    array's buffer (one copy only if it is strided, none otherwise).

    The same table (and the same Parquet bytes) as ``pyarrow.table(columns)``, without its cost: on
    numpy arrays ``pyarrow.table`` and ``pyarrow.array`` import pandas on first use (0.3-0.9 s of CPU
    measured), which the streaming writer paid inside the run, holding the interpreter the control
    loop needs. Columns of other dtypes (bool, object) go through ``pyarrow.array``.
    """
    import pyarrow as pa

    arrays = []
    for value in columns.values():
        a = np.ascontiguousarray(value)
        if a.ndim == 1 and a.dtype.kind in "fiu" and a.dtype.isnative:
            buffers = [None, pa.py_buffer(a)]  # no validity bitmap: NaN stays a value, as pa.array keeps it
            arrays.append(pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), buffers))
        else:
            arrays.append(pa.array(a))
    return pa.Table.from_arrays(arrays, names=list(columns))


class Recorder:
    """Collects rows as tuples and packs them into numpy blocks of ``chunk`` rows.

    Memory per row is 8 bytes a column once packed; at most ``chunk`` rows are held as Python tuples.
    ``sink`` (optional) receives each packed block (``dict`` of column arrays), e.g. a streaming logger.
    """

    __slots__ = ("_blocks", "_rows", "chunk", "keep", "names", "sink")

    def __init__(self, chunk: int = 8192, sink: Any = None, keep: bool = True) -> None:
        self._rows: list[tuple[float, ...]] = []
        self._blocks: list[np.ndarray] = []
        self.chunk = chunk
        self.sink = sink
        self.keep = keep
        self.names: tuple[str, ...] = RECORDED

    def with_true_state(self) -> None:
        """Rows carry :data:`TRUE_STATE` after :data:`RECORDED` (set before the first row)."""
        if self._rows or self._blocks:
            raise ValueError("the true-state columns must be declared before the first row")
        self.names = RECORDED + TRUE_STATE

    def append(self, row: tuple[float, ...]) -> None:
        """Add one row in :attr:`names` order (:data:`RECORDED`, then :data:`TRUE_STATE` if declared)."""
        self._rows.append(row)
        if len(self._rows) >= self.chunk:
            self.flush()

    def extend(self, block: np.ndarray) -> None:
        """Add rows already packed, ``(m, len(names))`` float64: the same blocks (and sink calls) as
        :meth:`append` of each row (the compiled loop, :mod:`cartpole_mj.plant.mujoco_compiled`)."""
        if self._rows:
            for row in block.tolist():
                self.append(tuple(row))
            return
        i, m = 0, len(block)
        while m - i >= self.chunk:
            part = block[i:i + self.chunk]
            if self.sink is not None:
                self.sink({name: part[:, j] for j, name in enumerate(self.names)})
            if self.keep:
                self._blocks.append(part)
            i += self.chunk
        if i < m:
            self._rows.extend(map(tuple, block[i:].tolist()))

    def flush(self) -> None:
        """Pack the pending rows."""
        if not self._rows:
            return
        rows = self._rows
        block = None
        if isinstance(rows[0][0], float):  # one run: a flat copy of the floats, a third cheaper than np.array
            try:
                block = np.fromiter(chain.from_iterable(rows), dtype=float,
                                    count=len(rows) * len(rows[0])).reshape(len(rows), -1)
            except (TypeError, ValueError):  # a value that is not a number (an array of a batch)
                block = None
        if block is None:  # a batch: each value is a (B,) array
            block = np.array(rows, dtype=float)
        rows.clear()
        if self.sink is not None:
            self.sink({name: block[:, i] for i, name in enumerate(self.names)})
        if self.keep:
            self._blocks.append(block)

    def columns(self) -> dict[str, np.ndarray]:
        """All kept rows as columns."""
        self.flush()
        data = np.concatenate(self._blocks) if self._blocks else np.empty((0, len(self.names)))
        return {name: np.ascontiguousarray(data[:, i]) for i, name in enumerate(self.names)}


@dataclass
class Trajectory:
    """Columns of a run (numpy arrays of equal length) plus metadata (JSON-serialisable)."""

    columns: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["t"])

    def save(self, path: str | Path, option: str = "--out") -> Path:
        """Write ``.parquet`` (pyarrow, metadata in the schema) or ``.npz`` by the suffix, whole or not at
        all (a failure is an :class:`~cartpole_mj.schema.files.OutputError` naming ``option``)."""
        path = Path(path)
        if path.suffix not in (".parquet", ".npz"):
            raise ValueError(f"trajectory file must end in .parquet or .npz, got {path.name!r}")
        with atomic_write(path, option, keep_suffix=True) as tmp:  # whole or not at all
            if path.suffix == ".parquet":
                import pyarrow.parquet as pq

                table = arrow_table(self.columns)
                table = table.replace_schema_metadata({META_KEY: json.dumps(self.meta)})
                pq.write_table(table, tmp, **PARQUET_OPTIONS)
            else:
                np.savez_compressed(tmp, **self.columns, __meta__=np.array(json.dumps(self.meta)))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`save`."""
        path = Path(path)
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            raw = (table.schema.metadata or {}).get(META_KEY.encode())
            if raw is None:  # a streamed file: the metadata is in the footer, written at the end
                raw = (pq.read_metadata(path).metadata or {}).get(META_KEY.encode(), b"{}")
            cols = {name: table.column(name).to_numpy() for name in table.column_names}
            return cls(cols, json.loads(raw))
        with np.load(path) as data:
            cols = {k: data[k] for k in data.files if k != "__meta__"}
            meta = json.loads(str(data["__meta__"])) if "__meta__" in data.files else {}
        return cls(cols, meta)


class ParquetTrajectoryWriter:
    """A :class:`Recorder` sink that streams a run to a ``.parquet`` trajectory file (module docstring).

    The runner binds ``derive`` (block -> block with :data:`DERIVED` columns) before the first block
    (:meth:`bind`), calls the writer with each block, then :meth:`finish` (metadata, metrics) or, if
    the run failed, :meth:`abort` (nothing is left behind). Blocks are derived, written and reduced
    to metrics by a background thread, so the control loop (the rig's real-time loop included) only
    hands over a reference; pyarrow is imported here, before the run.

    Parameters
    ----------
    path : path
        The trajectory file (``.parquet``); missing directories are created with the first block.
    max_pending : int
        Blocks that may wait for the writer thread (bounds the memory if the disk is slow:
        :func:`streamed_memory_bound`).
    commit : bool
        :meth:`finish` renames the finished file to ``path``; with False the caller does it with
        :meth:`commit` (after writing the files that belong with it), or drops it with :meth:`abort`.
    """

    def __init__(self, path: str | Path, max_pending: int = 4, commit: bool = True) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        from cartpole_mj.simulation.metrics import MetricsAccumulator

        self.path = Path(path)
        if self.path.suffix != ".parquet":
            raise ValueError(f"trajectory file must end in .parquet, got {self.path.name!r}")
        self._pa, self._pq = pa, pq
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._writer: Any = None
        self._derive: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None
        self.accumulator = MetricsAccumulator()
        self.meta: dict[str, Any] = {}
        self.rows = 0
        self._created: list[Path] = []
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, max_pending))
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._commit = commit

    def bind(self, derive: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]]) -> None:
        """Set the function adding the derived columns to a block."""
        self._derive = derive

    def __call__(self, block: dict[str, np.ndarray]) -> None:
        if self._error is not None:
            raise self._error
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name="trajectory-writer", daemon=True)
            self._thread.start()
        self._queue.put(block)

    def _work(self) -> None:
        while True:
            block = self._queue.get()
            if block is None:
                return
            if self._error is None:
                try:
                    self._write(block)
                except BaseException as exc:  # reported by the next call, finish() or abort()
                    self._error = exc

    def _write(self, block: dict[str, np.ndarray]) -> None:
        cols = self._derive(block) if self._derive is not None else block
        table = arrow_table(cols)
        if self._writer is None:
            missing = [d for d in (self.path.parent, *self.path.parent.parents) if not d.exists()]
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._created = missing  # removed again by abort() if still empty
            self._writer = self._pq.ParquetWriter(self._tmp, table.schema, **PARQUET_OPTIONS)
        self._writer.write_table(table)
        self.accumulator.add(cols)
        self.rows += table.num_rows

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the writer thread (a full disk: ``OSError``), or None."""
        return self._error

    def _drain(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None

    def finish(self, meta: dict[str, Any], extra_metrics: dict[str, Any] | None = None) -> dict[str, Any]:
        """Close the file with ``meta`` (plus ``metrics``) in its schema metadata; return the metrics.

        ``extra_metrics`` are added to the metrics of the rows (e.g. ``wall_time_s``, ``safety``).
        """
        self._drain()
        if self._error is not None:
            self.abort()
            raise self._error
        if self._writer is None:
            raise ValueError("no rows were written: a run has at least one control period")
        metrics = {**self.accumulator.result(), **(extra_metrics or {})}
        self.meta = {**meta, "metrics": metrics}
        self._writer.add_key_value_metadata({META_KEY: json.dumps(self.meta)})
        self._writer.close()
        self._writer = None
        if self._commit:
            self.commit()
        return metrics

    def commit(self) -> None:
        """Rename the finished file to ``path`` (done by :meth:`finish` unless ``commit=False``)."""
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the partial file (the run failed)."""
        self._drain()
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._tmp.unlink(missing_ok=True)
        for d in self._created:  # innermost first: only the directories this writer made, if empty
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
        self._created = []
