"""Headless batch experiments: parameter sweeps of the control schemes on the MuJoCo plant.

``run_sweep(spec, out)`` expands a :mod:`TOML spec <cartpole_mj.sweep.spec>` into scenarios, runs
them in fixed work units (:mod:`.runner`, with the batch engine of ``simulate_batch``) in this process,
on a local process pool or on a Dask cluster (:mod:`.execute`), persists every finished unit at
once (:mod:`.store`) and ends with a summary table and robustness maps (:mod:`.report`).

The public API: :func:`run_sweep`, :func:`load_spec` / :func:`parse_spec`, :func:`load_columns` (a
finished sweep's rows as numpy columns; ``cartpole_mj.results.load`` as a DataFrame) and
:func:`measure_rows` (rows with a measurement of each trajectory).
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cartpole_mj.sweep.rows import load_columns, measure_rows
    from cartpole_mj.sweep.spec import Scenario, SpecError, SweepSpec, load_spec, parse_spec

__all__ = ["Scenario", "SpecError", "SweepResult", "SweepSpec", "load_columns", "load_spec", "measure_rows",
           "parse_spec", "run_sweep"]

_LAZY = {"load_columns": "rows", "measure_rows": "rows", "Scenario": "spec", "SpecError": "spec",
         "SweepSpec": "spec", "load_spec": "spec", "parse_spec": "spec"}
"""Names loaded from their module on first use (PEP 562, :func:`__getattr__`): the spec needs the
composition layer (the design code) and the rows the runner (MuJoCo), which a submodule that only
holds a constant or a command line that only builds its parser do not."""


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


@dataclass
class SweepResult:
    """What :func:`run_sweep` produced."""

    out: Path
    results: Path
    n_runs: int
    n_computed_chunks: int
    n_skipped_chunks: int
    maps: list[Path]
    summary: list[str]
    wall_time_s: float
    cpu_time_s: float = 0.0
    """CPU seconds the workers spent computing chunks (all workers together)."""
    accounting: dict[str, Any] = field(default_factory=dict)
    """Where the CPU and wall time of the chunks went:
    :meth:`cartpole_mj.sweep.execute.PoolAccounting.as_dict` (worker and driver CPU seconds, bytes
    returned, the share of the cores the workers kept busy); empty if no chunk was computed."""
    n_failed: int = 0
    """Rows of ``results.parquet`` whose ``error`` is set (the run failed; metrics NaN)."""
    first_error: str = ""
    """The ``error`` of the first failed run (by ``run_id``), empty if none failed."""

    @property
    def all_failed(self) -> bool:
        """Every run of the sweep failed (the CLI then exits 1)."""
        return self.n_runs > 0 and self.n_failed >= self.n_runs


def _rrd(spec: SweepSpec, trajectories: dict[int, Any], out: Path) -> None:
    try:
        from cartpole_mj.viz.rerun_log import log_trajectory
    except ImportError:  # the viz module is optional
        print("sweep: cartpole_mj.viz not available; .rrd export skipped", file=sys.stderr)
        return
    (out / "rrd").mkdir(exist_ok=True)
    for run_id, traj in trajectories.items():
        log_trajectory(traj, out / "rrd" / f"run-{run_id:06d}.rrd")


def run_sweep(spec: SweepSpec | str | Path, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress: bool = True,
              maps: bool = True, quiet: bool = False, connect_timeout: float = 10.0) -> SweepResult:
    """Run a sweep and write ``out/results.parquet`` (one row per run) and its companions.

    Parameters
    ----------
    spec : SweepSpec or path
        The sweep (a TOML file is loaded and validated first).
    out : path
        Output directory (:mod:`.store`).
    workers : int, optional
        Local worker processes (default: all cores); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``).
    connect_timeout : float
        Seconds the scheduler has to answer; else :class:`~.store.StoreError` before anything is
        written (nothing is left in ``out``).
    resume : bool
        Continue an interrupted sweep in ``out``: finished chunks are not recomputed.
    progress : bool
        Progress bar with ETA on stderr.
    maps : bool
        Draw the robustness maps of ``spec.maps`` into ``out/maps/``.
    quiet : bool
        Do not print the summary table (nor the design check's line, printed on stderr before the
        runs: :mod:`cartpole_mj.sweep.checks`).
    """
    from cartpole_mj.sweep.execute import connect_scheduler, prestart
    from cartpole_mj.sweep.spec import SweepSpec, load_spec
    from cartpole_mj.sweep.store import ResultStore

    if scheduler is None and (workers or os.cpu_count() or 1) > 1:
        prestart()  # the pool's forkserver warms up while the spec loads and the store is set up
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    scenarios = spec.scenarios()
    out = Path(out)
    # connected before the store writes anything: an unreachable scheduler leaves nothing behind
    client = connect_scheduler(scheduler, connect_timeout) if scheduler is not None else None
    try:
        store = ResultStore(out, spec, scenarios, resume=resume)  # claims out: refused if another owns it
        try:
            return _run_store(spec, scenarios, store, out, workers, scheduler, progress, maps, quiet, client)
        finally:
            store.close()
    finally:
        if client is not None:
            client.close()


def _run_store(spec: SweepSpec, scenarios: list[Scenario], store: Any, out: Path, workers: int | None,
               scheduler: str | None, progress: bool, maps: bool, quiet: bool, client: Any) -> SweepResult:
    from cartpole_mj.sweep.execute import pending_chunks, run_chunks
    from cartpole_mj.sweep.report import columns_of, summary_lines, write_maps
    from cartpole_mj.sweep.runner import run_chunk

    done = store.done_chunks()
    todo = pending_chunks(scenarios, done)
    if not quiet and todo:  # the design check of every scenario, before the runs (issue 23)
        from cartpole_mj.sweep.checks import design_checks, summary_line

        checks = design_checks(scenarios)
        if any(v.level != "ok" for _, v in checks):  # said when there is something to say
            print(f"cartpole-mj: {summary_line(spec.name, checks)}", file=sys.stderr)
    workers = workers or os.cpu_count() or 1
    wall = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        n_done = sum(1 for s in scenarios if s.chunk in done)
        bar = tqdm(total=len(scenarios), initial=n_done, unit="run", file=sys.stderr,
                   desc=spec.name, dynamic_ncols=True)

    def on_part(part: Any) -> None:
        store.write_part(part)
        if bar is not None:
            bar.update(len(part.run_ids))

    acc = None
    try:
        acc = run_chunks(todo, spec.engine, store.fingerprint, workers, scheduler, on_part, client)
    finally:
        if bar is not None:
            bar.close()
        store.consolidate()
    if spec.rrd_runs:
        wanted = [s for s in scenarios if s.run_id in set(spec.rrd_runs)]
        trajs: dict[int, Any] = {}
        run_chunk(wanted, "loop", trajectories=trajs)
        _rrd(spec, trajs, out)
    table = store.table()
    ids = table.column("run_id").to_pylist() if table.num_columns else []
    if ids != [sc.run_id for sc in scenarios]:  # every run exactly once (the store verifies parts)
        from cartpole_mj.sweep.store import StoreError

        raise StoreError(f"--out: {out} holds {len(ids)} rows for {len(scenarios)} runs after the sweep")
    cols = columns_of(table)
    errors = [e for e in (table.column("error").to_pylist() if "error" in table.column_names else [])
              if e]
    summary = summary_lines(cols, spec.swept, spec.name)
    paths = write_maps(cols, spec.maps, out, tuple(spec.grid), spec.name, spec.facet) if maps and cols else []
    if not quiet:
        for line in summary:
            print(line)
        for p in paths:
            print(f"map: {p}")
    return SweepResult(out, out / "results.parquet", len(scenarios), acc.chunks, len(done), paths,
                       summary, time.perf_counter() - wall, acc.cpu_s,
                       acc.as_dict() if acc.chunks else {}, len(errors), errors[0] if errors else "")
