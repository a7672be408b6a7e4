"""Results as pandas DataFrames: a sweep directory or a run directory, metadata in ``df.attrs``.

:func:`load` recognises what it is given:

- a **sweep directory** (``cartpole-mj sweep SPEC --out DIR``): ``results.parquet`` -- one row per
  finished run, its scenario parameters and metrics -- with ``attrs["sweep"]`` (``sweep.json``: name,
  spec source, fingerprint, seed, engine, run and chunk counts) and ``attrs["pending_run_ids"]``
  (scenarios of ``scenarios.parquet`` without a result yet: an unfinished or resumed sweep). While
  a sweep is still running and ``results.parquet`` does not exist yet, the finished parts are read.
- a **run directory** (``cartpole-mj run --out DIR``): ``trajectory.parquet`` -- one row per
  control period -- with ``attrs["metrics"]`` (``metrics.json``) and ``attrs["meta"]`` (the
  trajectory's metadata: the run's configuration).
- a single ``results.parquet`` or ``trajectory.parquet`` file: its directory, as above.

pandas is an optional dependency (``pip install 'cartpole-mj[pandas]'``); without it :func:`load`
raises :class:`ImportError` saying how to install it. The files are Parquet, so polars
(``polars.read_parquet``) or pyarrow read them directly too.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["ResultsError", "load"]


class ResultsError(ValueError):
    """The path is neither a sweep nor a run directory (or its files are damaged)."""


def _pandas() -> Any:
    try:
        import pandas
    except ImportError:
        raise ImportError("cartpole_mj.results.load needs pandas: pip install 'cartpole-mj[pandas]' "
                          "(or read the Parquet files with pyarrow/polars)") from None
    return pandas


def _json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ResultsError(f"{path}: cannot read JSON ({exc})") from None


def _read(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise ResultsError(f"{path}: cannot read Parquet ({exc})") from None


def _sweep(directory: Path) -> pd.DataFrame:
    results = directory / "results.parquet"
    if results.is_file():
        table = _read(results)
    else:  # a sweep still running: only its finished chunks
        parts = sorted((directory / "parts").glob("chunk-*.parquet"))
        table = pa.concat_tables([_read(p) for p in parts], promote_options="default") if parts else None
    meta = _json(directory / "sweep.json")
    df = table.to_pandas() if table is not None else _pandas().DataFrame()
    if "run_id" in df.columns:
        df = df.sort_values("run_id", kind="stable").reset_index(drop=True)
    pending: list[int] = []
    scenarios = directory / "scenarios.parquet"
    if scenarios.is_file():
        ids = _read(scenarios).column("run_id").to_pylist()
        done = set(df["run_id"].tolist()) if "run_id" in df.columns else set()
        pending = sorted(int(i) for i in ids if i not in done)
    df.attrs.update({"kind": "sweep", "path": str(directory), "sweep": meta, "pending_run_ids": pending})
    return df


def _run(directory: Path) -> pd.DataFrame:
    from cartpole_mj.simulation.trajectory import Trajectory

    try:
        traj = Trajectory.load(directory / "trajectory.parquet")
    except (OSError, pa.ArrowException, ValueError) as exc:
        path = directory / "trajectory.parquet"
        raise ResultsError(f"{path}: cannot read the trajectory ({exc})") from None
    pandas = _pandas()
    df = pandas.DataFrame(dict(traj.columns))
    metrics_path = directory / "metrics.json"
    metrics = _json(metrics_path) if metrics_path.is_file() else {}
    df.attrs.update({"kind": "run", "path": str(directory), "metrics": metrics, "meta": traj.meta})
    return df


def load(path: str | Path) -> pd.DataFrame:
    """A sweep or run directory (or its ``results.parquet`` / ``trajectory.parquet``) as a DataFrame.

    Parameters
    ----------
    path : str or Path
        ``cartpole-mj sweep --out DIR`` or ``cartpole-mj run --out DIR`` (module docstring).

    Returns
    -------
    pandas.DataFrame
        Rows of the results (one per run) or of the trajectory (one per control period), with
        ``attrs["kind"]`` (``"sweep"`` or ``"run"``), ``attrs["path"]`` and the metadata.

    Raises
    ------
    ImportError
        pandas is not installed.
    ResultsError
        ``path`` is not a sweep or run directory, or a file in it cannot be read.
    """
    _pandas()
    p = Path(path)
    if p.is_file() and p.name in ("results.parquet", "trajectory.parquet"):
        p = p.parent
    if not p.is_dir():
        raise ResultsError(f"{p}: no such directory")
    if (p / "sweep.json").is_file():
        return _sweep(p)
    if (p / "trajectory.parquet").is_file():
        return _run(p)
    raise ResultsError(f"{p}: neither a sweep directory (sweep.json, results.parquet) nor a run "
                       "directory (trajectory.parquet, metrics.json)")
