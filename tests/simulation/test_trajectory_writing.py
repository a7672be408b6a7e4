"""Writing a trajectory costs little (issue 25): the streaming writer imports no pandas inside the run,
the Parquet files are plain-encoded the same way by ``Trajectory.save`` and the writer, the
buffer-wrapping table equals ``pyarrow.table`` to the byte, and the recorder's float packing equals
``numpy.array``. (The cost itself is measured by ``cartpole-mj bench``, never here.)"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cartpole_mj.simulation.trajectory import (
    PARQUET_OPTIONS,
    RECORDED,
    ParquetTrajectoryWriter,
    Recorder,
    Trajectory,
    arrow_table,
)

ROOT = Path(__file__).resolve().parents[2]


def _columns(n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    block = rng.normal(size=(n, 3))
    cols = {"t": np.arange(n) * 1e-3, "strided": block[:, 1], "mode": rng.integers(0, 3, n).astype(float),
            "count": rng.integers(-5, 5, n), "small": rng.normal(size=n).astype(np.float32),
            "flag": rng.random(n) > 0.5}
    cols["strided"][::7] = math.nan
    cols["t"][-1] = math.inf
    return cols


@pytest.mark.parametrize("seed", range(3))
def test_the_buffer_table_writes_the_bytes_of_pyarrow_table(tmp_path: Path, seed: int) -> None:
    cols = _columns(1000 + 37 * seed, seed)
    ours, theirs = arrow_table(cols), pa.table(cols)
    assert ours.schema == theirs.schema and ours.column_names == list(cols)
    for name in cols:
        assert np.array_equal(ours.column(name).to_numpy(), cols[name], equal_nan=True), name
    pq.write_table(ours, tmp_path / "a.parquet", **PARQUET_OPTIONS)
    pq.write_table(theirs, tmp_path / "b.parquet", **PARQUET_OPTIONS)
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()


def _encodings(path: Path) -> set[str]:
    meta = pq.read_metadata(path)
    return {e for g in range(meta.num_row_groups) for c in range(meta.num_columns)
            for e in meta.row_group(g).column(c).encodings}


def test_saved_and_streamed_files_are_plain_encoded_alike(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    cols = {name: rng.normal(size=3000) for name in (*RECORDED, "theta_wrapped")}  # what the metrics need
    Trajectory(cols, {"k": 1}).save(tmp_path / "saved.parquet")
    writer = ParquetTrajectoryWriter(tmp_path / "streamed.parquet")
    for a in range(0, 3000, 1000):
        writer({k: v[a:a + 1000] for k, v in cols.items()})
    writer.finish({"k": 1})
    for name in ("saved.parquet", "streamed.parquet"):
        assert not any("DICTIONARY" in e for e in _encodings(tmp_path / name)), name
        back = Trajectory.load(tmp_path / name)
        assert list(back.columns) == list(cols) and back.meta["k"] == 1
        assert all(np.array_equal(back[k], cols[k]) for k in cols)
    assert pq.read_schema(tmp_path / "saved.parquet").remove_metadata() == \
        pq.read_schema(tmp_path / "streamed.parquet").remove_metadata()


def test_a_streamed_run_imports_no_pandas(tmp_path: Path) -> None:
    """``pyarrow.table`` on numpy columns imports pandas on first use (0.3-0.9 s of CPU, paid inside
    the run while the writer thread held the interpreter); the writer builds its tables without it."""
    code = ("import sys\n"
            "from pathlib import Path\n"
            "from cartpole_mj.compose.simulate import RunConfig, simulate\n"
            "from cartpole_mj.simulation.trajectory import ParquetTrajectoryWriter, Recorder\n"
            "writer = ParquetTrajectoryWriter(Path(sys.argv[1]))\n"
            "simulate(RunConfig(duration=1.0), recorder=Recorder(chunk=300, sink=writer, keep=False))\n"
            "print('pandas' in sys.modules, writer.rows)\n")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "t.parquet")], capture_output=True,
                         text=True, timeout=240, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "1001"]
    assert len(Trajectory.load(tmp_path / "t.parquet")) == 1001


def test_the_float_packing_equals_numpy_array() -> None:
    rng = np.random.default_rng(3)
    rows = [(float(t), *rng.normal(size=5).tolist(), math.nan, np.float64(rng.normal()), int(k % 3),
             k % 2 == 0, -math.inf) for k, t in enumerate(np.arange(2500) * 1e-3)]
    rec = Recorder(chunk=1000)
    rec.names = tuple(f"c{i}" for i in range(len(rows[0])))
    for row in rows:
        rec.append(row)
    cols = rec.columns()
    expected = np.array(rows, dtype=float)
    for i, name in enumerate(rec.names):
        assert np.array_equal(cols[name], expected[:, i], equal_nan=True), name
        assert cols[name].dtype == np.float64


def test_batch_rows_of_arrays_still_pack() -> None:
    rec = Recorder(chunk=4)
    rec.names = ("t", "x")
    for k in range(6):
        rec.append((np.full(3, k * 1e-3), np.arange(3.0) + k))
    cols = rec.columns()
    assert cols["t"].shape == (6, 3) and np.array_equal(cols["x"][5], [5.0, 6.0, 7.0])
    rec = Recorder(chunk=4)  # a float time with array values (never mixed by the loop): numpy decides
    rec.names = ("t", "x")
    rec.append((0.0, np.arange(3.0)))
    with pytest.raises(ValueError):
        rec.flush()
