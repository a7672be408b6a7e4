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

import contextlib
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


def _verified_parts(directory: Path, fingerprint: str, chunks: dict[int, list[int]] | None
                    ) -> pa.Table | None:
    """The parts of a sweep still running, each checked against ``sweep.json`` (one check: ``--resume``'s)."""
    from cartpole_mj.sweep.store import _PART_NAME, check_part

    parts = sorted((directory / "parts").glob("chunk-*.parquet"))
    tables = []
    for p in parts:
        m = _PART_NAME.fullmatch(p.name)
        if m is None:
            continue
        chunk = int(m.group(1))
        expected = chunks.get(chunk) if chunks is not None else None
        if chunks is None:  # no scenario table: trust the part's own run ids, the rest is checked
            rec = (pq.read_metadata(p).metadata or {}) if p.is_file() else {}
            with contextlib.suppress(ValueError, TypeError, KeyError):
                expected = json.loads(rec[b"cartpole_mj.part"])["run_ids"]
        why = check_part(p, fingerprint, chunk, expected)
        if why is not None:
            raise ResultsError(f"{p}: refused, not a part of this sweep ({why})")
        tables.append(_read(p).replace_schema_metadata(None))
    return pa.concat_tables(tables, promote_options="default") if tables else None


def _check_results(path: Path, table: pa.Table, fingerprint: str, ids: list[int] | None) -> None:
    """``results.parquet`` must be this sweep's (its record) and hold each run at most once."""
    from cartpole_mj.sweep.store import RESULTS_KEY

    raw = (table.schema.metadata or {}).get(RESULTS_KEY)
    if raw is not None:  # files of earlier versions have no record: only the run ids are checked
        try:
            rec = json.loads(raw)
            rec_fp, n_rows = rec["fingerprint"], rec["n_rows"]
        except (ValueError, TypeError, KeyError):
            raise ResultsError(f"{path}: refused, its results record is corrupt") from None
        if rec_fp != fingerprint:
            raise ResultsError(f"{path}: refused, written by another sweep spec than "
                               f"{path.parent / 'sweep.json'}")
        if n_rows != table.num_rows:
            raise ResultsError(f"{path}: refused, {table.num_rows} rows where its record says {n_rows}")
        digests = rec.get("chunks")
        if isinstance(digests, dict) and "chunk" in table.column_names:
            from cartpole_mj.sweep.store import rows_digest

            by_chunk: dict[str, list[dict[str, Any]]] = {}
            for row in table.replace_schema_metadata(None).to_pylist():
                by_chunk.setdefault(str(row["chunk"]), []).append(row)
            if set(by_chunk) != set(digests):
                raise ResultsError(f"{path}: refused, its chunks differ from its record")
            bad = sorted((c for c, rows in by_chunk.items() if rows_digest(rows) != digests[c]), key=int)
            if bad:
                raise ResultsError(f"{path}: refused, checksum mismatch in chunk {bad[0]} "
                                   "(rows changed since written)")
    if "run_id" not in table.column_names:
        raise ResultsError(f"{path}: refused, no run_id column")
    run_ids = table.column("run_id").to_pylist()
    if len(set(run_ids)) != len(run_ids):
        raise ResultsError(f"{path}: refused, a run appears more than once")
    if ids is not None and not set(run_ids) <= set(ids):
        raise ResultsError(f"{path}: refused, run ids that are not in {path.parent / 'scenarios.parquet'}")


def _sweep(directory: Path) -> pd.DataFrame:
    meta = _json(directory / "sweep.json")
    fingerprint = meta.get("fingerprint") if isinstance(meta, dict) else None
    if not isinstance(fingerprint, str):
        raise ResultsError(f"{directory / 'sweep.json'}: not a sweep record (no fingerprint)")
    scenarios = directory / "scenarios.parquet"
    ids: list[int] | None = None
    chunks: dict[int, list[int]] | None = None
    if scenarios.is_file():
        scen = _read(scenarios)
        ids = scen.column("run_id").to_pylist()
        if "chunk" in scen.column_names:
            chunks = {}
            for rid, c in zip(ids, scen.column("chunk").to_pylist(), strict=True):
                chunks.setdefault(c, []).append(rid)
    results = directory / "results.parquet"
    if results.is_file():
        table = _read(results)
        _check_results(results, table, fingerprint, ids)
        table = table.replace_schema_metadata(None)
    else:  # a sweep still running: only its finished chunks, each verified
        table = _verified_parts(directory, fingerprint, chunks)
    df = table.to_pandas() if table is not None else _pandas().DataFrame()
    if "run_id" in df.columns:
        df = df.sort_values("run_id", kind="stable").reset_index(drop=True)
    pending: list[int] = []
    if ids is not None:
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
