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
- an **experiment directory** (``cartpole-mj experiment FILE.toml --out DIR``: ``DIR/<name>/``) or
  the ``--out`` directory of several (``experiment --all --out DIR``): one row per variant of each
  experiment, from its ``metrics.json`` -- ``experiment``, ``variant``, the thesis reference, the
  run's scheme/mode/plant, its metrics (nested ones flattened: ``final_state.theta``), the orbit
  summary (``orbit.closest_to_upright_deg``, ...) and the ``.rrd`` file of the variant -- with
  ``attrs["experiments"]`` (title, thesis, figure, files of each) and ``attrs["configs"]`` (the full
  configuration of every variant).
- a single ``results.parquet``, ``trajectory.parquet`` or experiment ``metrics.json``: its directory.

``backend="pandas"`` (default) returns a pandas DataFrame with the metadata in ``df.attrs``;
``backend="polars"`` a polars DataFrame and ``backend="arrow"`` a ``pyarrow.Table`` (the same
columns; the metadata of any backend: :func:`info`). pandas and polars are optional
(``pip install 'cartpole-mj[pandas]'`` / ``'cartpole-mj[polars]'``); without the one asked for,
:func:`load` raises :class:`ImportError` saying how to install it.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["BACKENDS", "ResultsError", "info", "load"]

BACKENDS = ("pandas", "polars", "arrow")
"""What :func:`load` can return."""


class ResultsError(ValueError):
    """The path is neither a sweep nor a run directory (or its files are damaged)."""


def _polars() -> Any:
    try:
        import polars
    except ImportError:
        raise ImportError("cartpole_mj.results.load(..., backend='polars') needs polars: "
                          "pip install 'cartpole-mj[polars]'") from None
    return polars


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


def _sweep(directory: Path) -> tuple[pa.Table | None, dict[str, Any]]:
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
    done: set[Any] = set()
    if table is not None and "run_id" in table.column_names:
        table = table.sort_by("run_id")  # a stable sort
        done = set(table.column("run_id").to_pylist())
    pending = sorted(int(i) for i in ids if i not in done) if ids is not None else []
    return table, {"kind": "sweep", "path": str(directory), "sweep": meta, "pending_run_ids": pending}


def _run(directory: Path) -> tuple[pa.Table, dict[str, Any]]:
    from cartpole_mj.simulation.trajectory import Trajectory

    try:
        traj = Trajectory.load(directory / "trajectory.parquet")
    except (OSError, pa.ArrowException, ValueError) as exc:
        path = directory / "trajectory.parquet"
        raise ResultsError(f"{path}: cannot read the trajectory ({exc})") from None
    table = pa.table(dict(traj.columns))
    metrics_path = directory / "metrics.json"
    metrics = _json(metrics_path) if metrics_path.is_file() else {}
    return table, {"kind": "run", "path": str(directory), "metrics": metrics, "meta": traj.meta}


EXPERIMENT_CONFIG_COLUMNS = ("scheme", "mode", "plant", "stabilizer", "swingup_law", "robust",
                             "design_source", "duration", "control_period", "x_ref")
"""Configuration fields of a variant that :func:`load` puts in columns (all of it: ``attrs["configs"]``)."""


def _experiment_doc(path: Path) -> dict[str, Any] | None:
    """The record of ``path`` if it is an experiment's ``metrics.json`` (``cartpole-mj experiment``:
    name and runs), else None (read once: the caller builds the table from it)."""
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    ok = isinstance(doc, dict) and isinstance(doc.get("runs"), dict) and "name" in doc
    return doc if ok else None


def _flat(prefix: str, value: Any, out: dict[str, Any]) -> None:
    """Nested dicts as ``a.b`` columns; lists stay lists."""
    if isinstance(value, dict):
        for k, v in value.items():
            _flat(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = value


def _experiments(records: list[tuple[Path, dict[str, Any]]], directory: Path
                 ) -> tuple[pa.Table, dict[str, Any]]:
    """The table of experiment records ``(metrics.json path, its record from _experiment_doc)``."""
    rows: list[dict[str, Any]] = []
    summaries: dict[str, Any] = {}
    configs: dict[str, dict[str, Any]] = {}
    for mpath, doc in records:
        runs = doc["runs"]
        name = str(doc.get("name", mpath.parent.name))
        files = doc.get("files") or {}
        summaries[name] = {k: doc.get(k) for k in ("title", "thesis", "thesis_result", "figure")}
        summaries[name].update(files=files, path=str(mpath.parent))
        configs[name] = {}
        for label, run in runs.items():
            if not isinstance(run, dict):
                raise ResultsError(f"{mpath}: runs.{label}: not a run record")
            config = run.get("config") or {}
            configs[name][label] = config
            rrd = files.get(f"rrd:{label}")
            row: dict[str, Any] = {"experiment": name, "variant": label, "thesis": doc.get("thesis"),
                                   "thesis_result": doc.get("thesis_result"),
                                   "rrd": str(mpath.parent / rrd) if rrd else None}
            row.update({k: config.get(k) for k in EXPERIMENT_CONFIG_COLUMNS})
            _flat("", run.get("metrics") or {}, row)
            _flat("orbit", run.get("orbit") or {}, row)
            rows.append(row)
    names = list(dict.fromkeys(k for r in rows for k in r))
    try:
        table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])
    except (pa.ArrowException, TypeError, ValueError) as exc:
        raise ResultsError(f"{directory}: experiment records of mixed types ({exc})") from None
    for i, field in enumerate(table.schema):  # a metric that is None in every row (a switch that never came)
        if pa.types.is_null(field.type):
            table = table.set_column(i, field.name, table.column(i).cast(pa.float64()))
    return table, {"kind": "experiment", "path": str(directory), "experiments": summaries, "configs": configs}


def _table(path: str | Path) -> tuple[pa.Table | None, dict[str, Any]]:
    """The table and the metadata of whatever ``path`` is (module docstring)."""
    p = Path(path)
    if p.is_file() and (p.name in ("results.parquet", "trajectory.parquet")
                        or (p.name == "metrics.json" and _experiment_doc(p) is not None)):
        p = p.parent
    if not p.is_dir():
        raise ResultsError(f"{p}: no such directory")
    if (p / "sweep.json").is_file():
        return _sweep(p)
    if (p / "trajectory.parquet").is_file():
        return _run(p)
    doc = _experiment_doc(p / "metrics.json")
    if doc is not None:
        return _experiments([(p / "metrics.json", doc)], p)
    inner = sorted((d / "metrics.json" for d in p.iterdir() if d.is_dir() and not d.name.startswith(".")),
                   key=lambda m: m.parent.name)
    found = [(m, d) for m in inner if (d := _experiment_doc(m)) is not None]
    if found:
        return _experiments(found, p)
    raise ResultsError(f"{p}: neither a sweep directory (sweep.json, results.parquet), a run directory "
                       "(trajectory.parquet, metrics.json) nor experiment output (<name>/metrics.json)")


def info(path: str | Path) -> dict[str, Any]:
    """The metadata :func:`load` puts in ``df.attrs`` (``kind``, ``path`` and those of the kind), for
    any backend."""
    return _table(path)[1]


def load(path: str | Path, backend: str = "pandas") -> Any:
    """A sweep, run or experiment directory (or its main file) as a DataFrame.

    Parameters
    ----------
    path : str or Path
        ``cartpole-mj sweep --out DIR``, ``cartpole-mj run --out DIR`` or ``cartpole-mj experiment ...
        --out DIR`` (``DIR`` or ``DIR/<name>``; module docstring).
    backend : {"pandas", "polars", "arrow"}
        What to return (the same columns and rows).

    Returns
    -------
    pandas.DataFrame, polars.DataFrame or pyarrow.Table
        Rows of the results (one per run), of the trajectory (one per control period) or of the
        experiments (one per variant). pandas: ``attrs["kind"]`` (``"sweep"``, ``"run"`` or
        ``"experiment"``), ``attrs["path"]`` and the metadata; the others: :func:`info`.

    Raises
    ------
    ImportError
        The backend's library is not installed.
    ResultsError
        ``path`` is none of these, or a file in it cannot be read.
    ValueError
        An unknown ``backend``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {', '.join(BACKENDS)}, got {backend!r}")
    lib = _pandas() if backend == "pandas" else _polars() if backend == "polars" else None
    table, attrs = _table(path)
    if backend == "arrow":
        return table if table is not None else pa.table({})
    if backend == "polars":
        return lib.from_arrow(table) if table is not None else lib.DataFrame()
    df = table.to_pandas() if table is not None else lib.DataFrame()
    df.attrs.update(attrs)
    return df
