"""``cartpole-mj sweep SPEC.toml``: a parameter sweep, locally or on a Dask cluster."""

from __future__ import annotations

import argparse
import os
import re
import shlex
import sys
from pathlib import Path

from cartpole_mj.cli._args import MAX_WORKERS, bounded_int, check_output_dir, positive_float
from cartpole_mj.cli._paths import output_path
from cartpole_mj.core.stopsignals import exit_code, signal_name, stop_once
from cartpole_mj.schema.limits import MAX_RUNS

__all__ = ["MAX_CONNECT_TIMEOUT", "register"]

MAX_CONNECT_TIMEOUT = 3600.0
"""Longest ``--connect-timeout`` [s] (socket timeouts overflow far beyond it)."""


def _connect_timeout(text: str) -> float:
    value = positive_float(text)
    if value > MAX_CONNECT_TIMEOUT:
        raise argparse.ArgumentTypeError(f"at most {MAX_CONNECT_TIMEOUT:g} s, got {text!r}")
    return value



def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a parameter sweep (TOML spec) and write results.parquet",
                       description="Expand a sweep spec into runs, execute them on local cores or on "
                       "a Dask distributed scheduler, and write DIR/results.parquet (one row per run), "
                       "DIR/scenarios.parquet/.csv (every seed) and robustness maps in DIR/maps/.")
    p.add_argument("spec", type=Path, help="sweep specification (TOML), e.g. experiments/sweeps/smoke.toml")
    p.add_argument("--out", type=output_path, default=None,
                   help="output directory, created with its parents (default: sweeps/<name>)")
    p.add_argument("--workers", type=bounded_int(1, MAX_WORKERS), default=None,
                   help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (runs on that cluster)")
    p.add_argument("--connect-timeout", type=_connect_timeout, default=10.0, metavar="SECONDS",
                   help=f"with --scheduler: seconds the scheduler has to answer (default 10, at most "
                   f"{MAX_CONNECT_TIMEOUT:g}); else one error line, exit 2, nothing written")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted sweep in --out without recomputing finished runs")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-maps", action="store_true", help="do not draw robustness maps")
    p.add_argument("--plant-file", type=Path, default=None, metavar="FILE",
                   help="base plant of every scenario (instead of the spec's [base] plant_file); "
                   "the spec's own keys override it")
    p.add_argument("--max-runs", type=bounded_int(1, 100 * MAX_RUNS), default=MAX_RUNS, metavar="N",
                   help=f"refuse a spec that expands to more than N runs (default {MAX_RUNS:,}); the "
                   "count is computed before anything is expanded")
    p.set_defaults(func=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    from cartpole_mj.cli import UsageError
    from cartpole_mj.simulation.outdir import OutputError
    from cartpole_mj.sweep import load_spec, run_sweep
    from cartpole_mj.sweep.store import StoreError

    if args.scheduler is None and (args.workers or os.cpu_count() or 1) > 1:
        from cartpole_mj.sweep.execute import prestart

        prestart()  # the local pool's forkserver imports and warms up while the spec is checked
    # every scenario, before anything is written
    spec = load_spec(args.spec, max_runs=args.max_runs, plant_file=args.plant_file)
    out = args.out if args.out is not None else Path("sweeps") / spec.name
    check_output_dir(out, "--out")
    if args.scheduler is not None and not re.fullmatch(r"([a-z]+://)?[^\s:/]+:\d{1,5}", args.scheduler):
        from cartpole_mj.cli import UsageError

        raise UsageError(f"--scheduler: expected an address like tcp://HOST:PORT, got {args.scheduler!r}")
    try:
        with stop_once():  # SIGINT, SIGTERM, SIGHUP: finished parts kept, nothing half-written
            res = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                            progress=not args.no_progress, maps=not args.no_maps,
                            connect_timeout=args.connect_timeout)
    except KeyboardInterrupt as exc:  # StopSignal: SIGINT, SIGTERM, SIGHUP (cli.main)
        n = len(list((out / "parts").glob("chunk-*.parquet"))) if (out / "parts").is_dir() else 0
        again = shlex.join(["cartpole-mj", "sweep", str(args.spec), "--out", str(out), "--resume",
                            *(["--plant-file", str(args.plant_file)] if args.plant_file else [])])
        print(f"cartpole-mj: sweep {spec.name} stopped by {signal_name(exc)}: {n} finished chunk(s) kept "
              f"in {out}; continue with: {again}", file=sys.stderr)
        return exit_code(exc)
    except StoreError as exc:
        raise UsageError(str(exc)) from exc
    except OutputError as exc:  # a full disk, a read-only directory: the finished parts are kept
        print(f"cartpole-mj: error: {exc.strerror}; finished parts are kept, rerun with --resume "
              "once it can be written", file=sys.stderr)
        return 1
    if res.all_failed:
        print(f"cartpole-mj: error: sweep {spec.name}: all {res.n_runs} runs failed "
              f"(first: {' '.join(res.first_error.split())}); rows in {res.results}", file=sys.stderr)
        return 1
    if res.n_failed:
        print(f"cartpole-mj: warning: sweep {spec.name}: {res.n_failed} of {res.n_runs} runs failed "
              f"(column 'error' of {res.results})", file=sys.stderr)
    return 0
