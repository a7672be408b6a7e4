"""``cartpole-mj experiment``: run thesis experiments from TOML configs (``experiments/*.toml``).

Each experiment writes ``OUT/<name>/metrics.json``, one ``.rrd`` per variant (open with
``cartpole-mj view``) and ``<name>.png`` laid out like the thesis figure. All configs are validated
before the first run starts, so a bad key in any file stops everything with one error line.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from cartpole_mj.cli._args import add_robust_option, add_swingup_option, check_output_dir, check_output_file
from cartpole_mj.cli._paths import output_path
from cartpole_mj.core.stopsignals import exit_code, signal_name, stop_once
from cartpole_mj.simulation.outdir import OutputError, pid_alive, replace_dir

__all__ = ["MAX_PERIODS", "MAX_RUNS", "default_experiments_dir", "register"]

MAX_RUNS = 64
"""Most runs (variants) one experiment config may define (the thesis figures have at most 4)."""
MAX_PERIODS = 100_000_000
"""Most control periods one invocation may simulate in total (about 28 h of 1-kHz simulation)."""


def default_experiments_dir() -> Path:
    """``./experiments`` when it exists, else the repository's ``experiments/``."""
    here = Path("experiments")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[2] / "experiments"


def _natural_key(path: Path) -> list[object]:
    """Sort ``fig4_6`` before ``fig4_10`` (numbers compared as numbers)."""
    import re

    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.stem)]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="run thesis experiments from TOML configs (metrics, .rrd, PNG)",
                       description="Run thesis experiments from TOML configs (experiments/*.toml): "
                       "writes OUT/<name>/metrics.json, one .rrd per variant and a PNG laid out like "
                       "the thesis figure. All configs are validated before the first run.")
    p.add_argument("files", nargs="*", type=Path, metavar="FILE.toml",
                   help="experiment config(s) (or --all)")
    p.add_argument("--all", action="store_true",
                   help="run every experiments/*.toml (see --dir) with a progress bar; not with FILE.toml")
    p.add_argument("--dir", type=Path, default=None,
                   help="directory of configs for --all (default ./experiments or the repo's)")
    p.add_argument("--out", type=output_path, default=Path("runs/experiments"),
                   help="output directory, created with its parents (default runs/experiments)")
    p.add_argument("--no-rrd", action="store_true", help="skip the rerun recordings")
    p.add_argument("--no-png", action="store_true", help="skip the figures")
    p.add_argument("--check", action="store_true", help="validate the configs only, run nothing")
    p.add_argument("--markdown", type=output_path, default=None, metavar="FILE.md",
                   help="also write a Markdown table of the measured results next to the thesis results")
    p.add_argument("--figures", type=output_path, default=None, metavar="DIR",
                   help="with --markdown: copy the PNGs to DIR (e.g. docs/figures) and link the copies")
    p.add_argument("--progress", action="store_true", help="progress bar (always on with --all)")
    p.add_argument("--plant-file", type=Path, default=None, metavar="FILE",
                   help="plant file overriding each config's plant (its plant_file and [plant]); "
                   "a variant's own plant table still applies on top")
    add_robust_option(p)
    add_swingup_option(p, default=None, extra=". Given, it replaces the swing-up law of every run of "
                       "every config (default: each config's own, [run] swingup = \"NAME\")")
    p.set_defaults(func=_experiment)


def _run_staged(exp: Any, out: Path, progress: Any, rrd: bool, png: bool, written: list[dict]) -> None:
    """:func:`run_experiment` into a hidden staging directory of ``out``, then moved to ``out/<name>``
    and its summary appended to ``written``.

    ``out/<name>`` is therefore either its previous content or the complete new one: a stop signal, a
    full disk or an error while the files are written leaves no partial directory (the staging one is
    removed). The move and the append are one step for a stop signal (:func:`deferred`), so
    ``written`` always lists exactly the experiments in ``out``.
    """
    import shutil

    from cartpole_mj.core.stopsignals import deferred
    from cartpole_mj.experiment.config import run_experiment

    stage = out / f".{exp.name}.{os.getpid()}.tmp"
    for old in out.glob(f".{exp.name}.*.tmp"):  # left by a killed run (kill -9): its pid is gone
        pid = old.name[len(exp.name) + 2:-4]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
    try:
        try:
            stage.mkdir(parents=True, exist_ok=True)
            summary = run_experiment(exp, stage, progress=progress, rrd=rrd, png=png)
            with deferred():  # a stop signal here is raised after both, not between them
                replace_dir(stage / exp.name, out / exp.name)
                written.append(summary)
        except OSError as exc:
            raise OutputError(exc.errno, f"--out: cannot write {out / exp.name}: "
                              f"{exc.strerror or ' '.join(str(exc).split())}") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _progress_counter(bar: Any, total: int) -> Any:
    """``progress(k, n)`` of each run (:func:`~cartpole_mj.simulation.loop.run_loop`: ``k`` periods of the
    run's ``n`` done, ``(n, n)`` once at its end) summed over the runs onto ``bar``, never past ``total``."""
    done = [0]

    def progress(k: int, n: int) -> None:
        bar.update(max(0, min(total, done[0] + k) - bar.n))
        if k >= n:
            done[0] += n

    return progress


def _experiment(args: argparse.Namespace) -> int:
    from cartpole_mj.cli import UsageError
    from cartpole_mj.experiment.config import load_experiment
    from cartpole_mj.simulation.outdir import write_text

    files = list(args.files)
    if args.all and files:
        raise UsageError(f"--all: runs every config of --dir; give FILE.toml arguments or --all, not both "
                         f"(got {files[0]})")
    if args.dir is not None and not args.all:
        raise UsageError("--dir: only with --all (the directory whose configs --all runs)")
    if args.figures is not None and args.markdown is None:
        raise UsageError("--figures: only with --markdown (the figures are copied for that table)")
    if args.all:
        folder = args.dir or default_experiments_dir()
        if not folder.is_dir():
            raise UsageError(f"--dir: {folder} is not a directory")
        files += sorted(folder.glob("*.toml"), key=_natural_key)
    if not files:
        raise UsageError("FILE.toml: give one or more experiment configs, or --all")
    check_output_dir(args.out, "--out")
    check_output_file(args.markdown, "--markdown", create_parent=True)
    check_output_dir(args.figures, "--figures")
    # validate everything before running
    experiments = [load_experiment(f, plant_file=args.plant_file) for f in files]
    if args.robust:  # every run of every config with the robust preset
        from dataclasses import replace

        experiments = [replace(e, runs=tuple((lbl, c.with_(robust=True)) for lbl, c in e.runs))
                       for e in experiments]
    if args.swingup is not None:  # every run of every config with this swing-up law
        from dataclasses import replace

        experiments = [replace(e, runs=tuple((lbl, c.with_(swingup_law=args.swingup)) for lbl, c in e.runs))
                       for e in experiments]
    for e in experiments:
        if len(e.runs) > MAX_RUNS:
            raise UsageError(f"{e.path}: variants: {len(e.runs)} runs, at most {MAX_RUNS} per experiment")
    periods = sum(round(c.duration / c.control_period) for e in experiments for _, c in e.runs)
    if periods > MAX_PERIODS:
        raise UsageError(f"FILE.toml: {periods:,} control periods in total, at most {MAX_PERIODS:,} "
                         "per invocation (split the configs or shorten [run] duration)")
    names = [e.name for e in experiments]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise UsageError(f"name: two configs share the experiment name {sorted(dup)[0]!r}")
    for opt, path in (("--markdown", args.markdown), ("--figures", args.figures)):
        if path is not None and path.exists() and path.is_dir() == (opt == "--markdown"):
            what = "a" if opt == "--markdown" else "not a"
            raise UsageError(f"{opt}: {path} exists and is {what} directory")
    if args.check:
        for e in experiments:
            print(f"ok  {e.path}  ({e.name}: {len(e.runs)} run(s), figure {e.figure})")
        return 0
    bar = None
    progress = None
    if args.all or args.progress:
        from tqdm import tqdm

        bar = tqdm(total=periods, unit="step", file=sys.stderr, desc="experiments")
        progress = _progress_counter(bar, periods)

    summaries: list[dict] = []
    try:
        with stop_once():  # SIGINT, SIGTERM, SIGHUP: finished experiments kept, none half-written
            for exp in experiments:
                if bar is not None:
                    bar.set_postfix_str(exp.name)
                _run_staged(exp, args.out, progress, not args.no_rrd, not args.no_png, summaries)
    except KeyboardInterrupt as exc:  # StopSignal: SIGINT, SIGTERM, SIGHUP (cli.main)
        if bar is not None:
            bar.close()
        rest = [str(e.path) for e in experiments[len(summaries):]]
        again = shlex.join(["cartpole-mj", "experiment", *rest, "--out", str(args.out)])
        print(f"cartpole-mj: experiment stopped by {signal_name(exc)}: {len(summaries)} of "
              f"{len(experiments)} written to {args.out}, none half-written; run the rest with: {again}",
              file=sys.stderr)
        return exit_code(exc)
    except OutputError as exc:
        print(f"cartpole-mj: error: {exc.strerror}", file=sys.stderr)
        return 1
    if bar is not None:
        bar.close()
    for s in summaries:
        print(f"{s['name']} ({s['thesis']}; thesis: {s['thesis_result']})")
        for label, run in s["runs"].items():
            m, orbit = run["metrics"], run["orbit"]
            st = m["switch_time"]
            print(f"  {label:<12} switch {'never' if st is None else f'{st:.3f} s':>9}  "
                  f"stabilized {m['stabilized']!s:<5}  "
                  f"closest to upright {orbit['closest_to_upright_deg']:6.2f} deg "
                  f"(|theta_dot| {orbit['theta_dot_at_closest']:.2f})  turns {orbit['full_turns']:>2}  "
                  f"E(end) {orbit['E_final_mean']:+.3f}  |x_c|max {m['max_abs_x_c']:.3f} m")
    if args.markdown is not None:
        from cartpole_mj.experiment.config import gallery_markdown

        table = gallery_markdown(summaries, args.out, args.markdown, args.figures)
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        write_text(args.markdown, table, "--markdown")
        print(f"wrote {args.markdown}")
    print(f"wrote {len(summaries)} experiment(s) to {args.out}")
    return 0
