"""``cartpole-mj run``: one run of a scheme on MuJoCo (or the ideal SNF), metrics and trajectory."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from cartpole_mj.cli._args import (
    add_design_option,
    add_plant_options,
    add_robust_option,
    add_scheme_options,
    add_swingup_option,
    check_output_dir,
    check_output_file,
    run_config_from,
)
from cartpole_mj.cli._paths import ensure_parent, output_path
from cartpole_mj.cli.view import add_web_options
from cartpole_mj.core import jsonsafe

if TYPE_CHECKING:
    from cartpole_mj.compose.simulate import RunConfig, RunResult
    from cartpole_mj.simulation.trajectory import ParquetTrajectoryWriter
    from cartpole_mj.viz.web import WebViewer

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a control scheme (default: the thesis's full explicit scheme)",
                       description="Run a control scheme on the MuJoCo plant. Default: the thesis's "
                       "full explicit scheme, Ebar* = 1.44, r1 = 0.0276, x_c* = 0, 30 s, from "
                       "theta = pi, theta_dot = pi/180 (Fig. 4.13-4.14).")
    add_scheme_options(p)
    add_robust_option(p)
    add_swingup_option(p)
    add_plant_options(p)
    add_design_option(p)
    p.add_argument("--plant", default="mujoco", choices=["mujoco", "snf"],
                   help="mujoco (default) or snf (the ideal model the thesis proves things on)")
    p.add_argument("--out", type=output_path, default=None,
                   help="directory for trajectory.parquet and metrics.json")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object of metrics")
    p.add_argument("--progress", action="store_true", help="progress bar on stderr")
    p.add_argument("--safety", action="store_true",
                   help="run inside the rig's safety envelope (controlled stop on any violation)")
    p.add_argument("--rerun", type=output_path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording (headless; open it with 'cartpole-mj view FILE.rrd')")
    p.add_argument("--spawn", action="store_true", help="stream the run live to a new rerun viewer")
    add_web_options(p, "the run streamed to it live")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    config = run_config_from(args)  # validates everything before anything runs or is written
    check_output_dir(args.out, "--out")
    check_output_file(args.rerun, "--rerun", ".rrd", create_parent=True)
    if args.out is None:
        return _run_checked(args, config)
    from cartpole_mj.cli import UsageError
    from cartpole_mj.simulation.outdir import ClaimError, OutputError, claim

    try:  # this process is --out's only writer (a second run or sweep into it is refused)
        owned = claim(args.out, "--out", "run")
    except ClaimError as exc:
        raise UsageError(str(exc)) from None
    except OutputError as exc:
        print(f"cartpole-mj: error: {exc.strerror}", file=sys.stderr)
        return 1
    ok = False
    try:
        code = _run_checked(args, config)
        ok = True
        return code
    except OutputError as exc:  # a full disk, a read-only directory: one line, nothing half-written
        print(f"cartpole-mj: error: {exc.strerror}", file=sys.stderr)
        return 1
    finally:
        owned.release(keep=ok)  # failed: the directories it created go again if still empty


def _run_checked(args: argparse.Namespace, config: RunConfig) -> int:
    progress = None
    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=round(config.duration / config.control_period), unit="step", file=sys.stderr)

        def progress(k: int, n: int) -> None:
            bar.update(k - bar.n)

    viewer = None
    if args.web:
        from cartpole_mj.cli import UsageError
        from cartpole_mj.cli.view import serve_from_args

        if args.spawn:
            raise UsageError("--web: stream either to a native viewer (--spawn) or to the web viewer (--web)")
        viewer = serve_from_args(args, [], out=sys.stderr if args.json else sys.stdout)
    try:
        return _run_and_report(args, config, progress, bar, viewer)
    finally:
        if viewer is not None:
            viewer.close()


def _run_and_report(args: argparse.Namespace, config: RunConfig, progress: Callable[[int, int], None] | None,
                    bar: object, viewer: WebViewer | None) -> int:
    from cartpole_mj.compose.design_check import design_check
    from cartpole_mj.compose.simulate import check_design, design_plant, simulate

    # the design check, before the run (issue 23): one line when the plant is infeasible or the
    # gate uncertified (the verdict is in the metrics either way); the run goes on whatever it says
    check_design(config)  # the design's own conditions first (their error is the one line)
    verdict = design_check(config, design_plant(config))
    if verdict.level != "ok":
        print(f"cartpole-mj: {verdict.line()}", file=sys.stderr)
    live = args.spawn or viewer is not None
    writer = None
    streamed = args.out is not None and args.rerun is None and not live
    if live:
        result = _simulate_live(config, ensure_parent(args.rerun), progress, viewer)
    elif streamed:  # rows straight to OUT/trajectory.parquet: memory does not grow with --duration
        result, writer = _simulate_streamed(config, args.out, progress, args.safety)
    else:  # without --out or --rerun no row is needed: the metrics are reduced as the run goes
        result = simulate(config, progress=progress, safety=args.safety or None,
                          keep_trajectory=args.rerun is not None or args.out is not None)
        if args.rerun is not None:
            from cartpole_mj.viz.rerun_log import log_trajectory

            log_trajectory(result.trajectory, ensure_parent(args.rerun))
    if bar is not None:
        bar.close()
    m = result.metrics
    if args.out is not None:
        try:
            _write_run(args.out, result, m, writer if streamed else None)
        except BaseException:
            if writer is not None:
                writer.abort()  # its temporary file too (interrupted here)
            raise
    if args.json:
        print(jsonsafe.dumps(m))
    else:
        _print_summary(config, m, result.scheme.stabilizer.name)
    if m.get("end_stop_contacts"):  # never silent: the verdict is already False (metrics docstring)
        print(f"cartpole-mj: warning: {_end_stop_text(config, m)}: the run is not a success", file=sys.stderr)
    fault = (m.get("safety") or {}).get("fault")
    if fault is not None:  # the run ended in a controlled stop: say so and fail, like `rig`
        print(f"cartpole-mj: safety stop at t = {m['safety']['t_fault']:.3f} s: {fault}", file=sys.stderr)
    if viewer is not None:  # the run is done; keep serving it until Ctrl-C
        from cartpole_mj.cli.view import wait_until_interrupted

        served = wait_until_interrupted(viewer, out=sys.stderr if args.json else sys.stdout)
        return 1 if fault is not None else served
    return 1 if fault is not None else 0


def _write_run(out: Path, result: RunResult, metrics: dict, writer: ParquetTrajectoryWriter | None) -> None:
    """``out/trajectory.parquet`` and ``out/metrics.json``, whole or not at all.

    Both are written to temporary files first (the streamed trajectory by ``writer``) and renamed at
    the end, so a full disk leaves the directory as it was
    (:class:`~cartpole_mj.simulation.outdir.OutputError`
    names the file).
    """
    from cartpole_mj.simulation.outdir import OutputError, atomic_write

    with atomic_write(out / "metrics.json") as tmp_metrics:
        tmp_metrics.write_text(jsonsafe.dumps(metrics, indent=2) + "\n")
        if writer is None:
            result.trajectory.save(out / "trajectory.parquet")  # atomic itself
        else:
            try:
                writer.commit()
            except OSError as exc:
                raise OutputError(exc.errno, f"--out: cannot write {writer.path}: {exc.strerror}") from None


def _simulate_streamed(config: RunConfig, out: Path, progress: Callable[[int, int], None] | None,
                       safety: bool) -> tuple[RunResult, ParquetTrajectoryWriter]:
    """:func:`simulate` with the rows streamed to ``out/trajectory.parquet`` (bounded memory).

    The file is left under its temporary name: :func:`_write_run` renames it with ``metrics.json``.
    """
    from cartpole_mj.compose.simulate import simulate
    from cartpole_mj.simulation.outdir import OutputError
    from cartpole_mj.simulation.trajectory import ParquetTrajectoryWriter, Recorder

    writer = ParquetTrajectoryWriter(out / "trajectory.parquet", commit=False)
    try:
        return simulate(config, progress=progress, safety=safety or None,
                        recorder=Recorder(sink=writer, keep=False)), writer
    except BaseException as exc:
        writer.abort()  # nothing half-written
        if isinstance(exc, OSError) and writer.error is exc:  # the disk, not the run, failed
            raise OutputError(exc.errno, f"--out: cannot write {writer.path}: "
                              f"{exc.strerror or ' '.join(str(exc).split())}") from None
        raise


def _simulate_live(config: RunConfig, rrd: Path | None,
                   progress: Callable[[int, int], None] | None, web: WebViewer | None = None) -> RunResult:
    """Run ``config`` while streaming each 0.1-s block to a spawned viewer, or to the web viewer
    ``web`` (and ``rrd`` if given)."""
    from cartpole_mj.cli import UsageError
    from cartpole_mj.compose.simulate import make_plant, make_scheme, simulate
    from cartpole_mj.simulation.trajectory import Recorder
    from cartpole_mj.viz.meta import LogMeta
    from cartpole_mj.viz.rerun_log import NoDisplayError, RerunLogger, open_recording

    plant = make_plant(config)
    meta = LogMeta.from_trajectory({"config": config.to_dict()})
    try:
        rec = open_recording(rrd, spawn=web is None, title=meta.title, footer=False,
                             grpc_url=None if web is None else web.grpc_url, meta=meta)
    except NoDisplayError as exc:
        raise UsageError(str(exc)) from None
    logger = RerunLogger(rec, meta, storages=make_scheme(config, plant).storages)
    chunk = max(1, round(0.1 / config.control_period))
    result = simulate(config, plant=plant, progress=progress, recorder=Recorder(chunk=chunk, sink=logger))
    try:
        rec.flush(timeout_sec=10.0)  # bounded: a viewer that failed to start must not hang the run
    except RuntimeError as exc:
        print(f"cartpole-mj: warning: the live viewer did not receive everything ({exc})", file=sys.stderr)
    rec.disconnect()
    return result


def _print_summary(config: RunConfig, m: dict, stabilizer: str) -> None:
    from cartpole_mj.cli._summary import scheme_header, switch_text, uses_target_energy

    p = config.plant_params
    print(f"{scheme_header(config, stabilizer)} plant={config.plant} design={config.design_source} "
          + (f"Ebar*={config.swingup.Ebar_star} " if uses_target_energy(config) else "")
          + f"r1={p.r1} kv={p.kv} "
          f"(tau={p.inner_loop_time_constant*1e3:.1f} ms)")
    tts = m["time_to_stabilize"]
    print(f"  {switch_text(config, m)}stabilized: {m['stabilized']}"
          + (f"   robust: stabiliser held from {'never' if tts is None else f'{tts:.3f} s'}"
             if config.mode == "full" and (config.robust or config.swingup_law != "thesis") else ""))
    fs = m["final_state"]
    print(f"  final: theta(wrapped)={m['final_theta_wrapped']:+.4f} rad  x_c={fs['x_c']:+.4f} m  "
          f"theta_dot={fs['theta_dot']:+.4f}  x_c_dot={fs['x_c_dot']:+.4f}")
    print(f"  peaks: |x_c|={m['max_abs_x_c']:.3f} m  |v_bar|={m['max_abs_velocity_command']:.3f} m/s  "
          f"|F|={'-' if m['max_abs_force'] is None else format(m['max_abs_force'], '.2f')} N   "
          f"wall {m['wall_time_s']:.2f} s")
    if m.get("end_stop_contacts") is not None:
        print(f"  end stops: {_end_stop_text(config, m)}")


def _end_stop_text(config: RunConfig, m: dict) -> str:
    """The end-stop metrics in words."""
    n, t = m["end_stop_contacts"], m["end_stop_time"]
    track = f"+-{config.plant_params.track_half_length:.3f} m"
    if not n:
        return f"{track}, never reached"
    return (f"the cart hit the end stop ({track}) {n} time{'s' if n != 1 else ''}, {t:.3f} s at the "
            f"stop, peak |x_c| = {m['max_abs_x_c']:.3f} m")
