"""``cartpole-mj identify``: fit plant parameters to recordings; write a plant file."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from cartpole_mj.cli._args import (
    add_plant_options,
    bounded_int,
    check_output_file,
    plant_params_from,
    positive_float,
)

__all__ = ["EXIT_POOR_MODEL", "register"]

EXIT_POOR_MODEL = 3
"""Exit status of a fit whose verdict is poor (without ``--accept-poor``)."""


def register(sub: argparse._SubParsersAction) -> None:
    from cartpole_mj.sysid.fit_names import DEFAULT_FIT, FITTABLE, MAX_DELAY, POOR_RATIO

    p = sub.add_parser("identify", help="fit plant parameters to recordings (positions + v_bar); write a "
                       "plant file", description="Least squares over windowed MuJoCo rollouts "
                       "(cartpole_mj.sysid.identify) on the first 75 % of each recording. With no "
                       f"options it fits {', '.join(DEFAULT_FIT)} (plus ki for a PI base plant), scans "
                       f"the actuation delay over 0-{MAX_DELAY * 1e3:g} ms, and picks the model structure "
                       "(delay, P or PI loop, each with its own delay scan) by BIC, printed. SCALE: "
                       "positions under a velocity command "
                       "cannot tell one overall mass scale (every mass, gain, damping and friction times "
                       "one constant moves the same), so m_c is the reference: --mc or --base-plant-file "
                       "give the measured cart mass, else m_c = 1 and the masses are RELATIVE (the "
                       "output says so); the identifiable combinations (mass ratio, kv and friction per "
                       "mass, per pendulum inertia, l_eq, delay) are absolute either way. LENGTH: l (pivot "
                       "to tip) is taken from --base-plant-file; without it the default l = 0.484 m is "
                       "kept while the recorded l_eq is within its reach (2/3 l to l), else l is fitted "
                       "as an equivalent point mass (the motion tells l_eq and m h / M, not the rod's "
                       "share: the output's length says what was fixed by convention). Output: "
                       "estimates and combinations with 95 % "
                       f"intervals, the residual against the noise floor (verdict poor above "
                       f"{POOR_RATIO:g} x: no plant file, exit {EXIT_POOR_MODEL}) and the prediction "
                       "error on the held-out last 25 %.")
    p.add_argument("recordings", type=Path, nargs="+", metavar="RECORDING",
                   help="trajectory files (.parquet / .npz) with t, theta, x_c, v_bar")
    p.add_argument("--out", type=Path, required=True, help="plant file to write (TOML)")
    p.add_argument("--fit", default=None,
                   help=f"comma-separated fields to fit, of {', '.join(FITTABLE)}, and actuation_delay "
                   "(scanned over whole control periods up to --max-delay-periods); default: "
                   f"{','.join(DEFAULT_FIT)} (+ ki for a PI loop) and the delay over "
                   f"0-{MAX_DELAY * 1e3:g} ms "
                   "in physics timesteps, the structure chosen by BIC")
    p.add_argument("--max-delay-periods", type=bounded_int(0, 200), default=5,
                   help="largest actuation delay scanned [control periods] (with --fit ...,actuation_delay)")
    p.add_argument("--window", type=positive_float, default=1.0, help="fitting window [s] (default 1)")
    p.add_argument("--figure", type=Path, default=None, help="PNG of prediction vs recording (held-out part)")
    p.add_argument("--base-plant-file", type=Path, default=None, metavar="F",
                   help="plant file whose fields not fitted stay (same as --plant-file)")
    add_plant_options(p)
    p.add_argument("--accept-poor", action="store_true",
                   help="write the plant file and exit 0 even if the verdict is poor (residual above "
                   "POOR_RATIO x the recordings' noise floor; without it a poor fit writes no plant file "
                   f"and exits {EXIT_POOR_MODEL})")
    p.add_argument("--progress", choices=("auto", "on", "off"), default="auto",
                   help="progress bar on stderr (auto: when stderr is a terminal)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object (strict JSON: a "
                   "non-finite number is null, listed under null_reasons)")
    p.set_defaults(func=_identify)


def _identify(args: argparse.Namespace) -> int:
    from cartpole_mj.core.jsonsafe import dumps
    from cartpole_mj.core.params import ParameterError
    from cartpole_mj.schema import save_plant_file
    from cartpole_mj.sysid.identify import POOR_RATIO, identify
    from cartpole_mj.sysid.replay import load_recording, replay

    check_output_file(args.out, "--out")
    check_output_file(args.figure, "--figure", ".png")
    if args.base_plant_file is not None:
        if args.plant_file is not None:
            raise ParameterError("--base-plant-file", "give --base-plant-file or --plant-file, not both")
        args.plant_file = args.base_plant_file
    base = plant_params_from(args)
    m_c_known = args.plant_file is not None or args.mc is not None
    if args.fit is None:
        fields, delay = None, False
    else:
        fields = tuple(f.strip() for f in args.fit.split(",") if f.strip())
        delay = "actuation_delay" in fields
        fields = tuple(f for f in fields if f != "actuation_delay")
        if not fields:
            raise ParameterError("--fit", "no field to fit")
    recs = [load_recording(r) for r in args.recordings]
    parts = _check_before_fit(args, recs, base, fields, delay)
    progress = sys.stderr.isatty() if args.progress == "auto" else args.progress == "on"
    periods = (tuple(range(args.max_delay_periods + 1)) if delay else ()) if fields is not None else None
    res = identify([a for a, _ in parts], base, fields, args.window, periods, m_c_known=m_c_known,
                   progress=progress, length_known=args.plant_file is not None)
    held = [replay(b, res.params, args.window) for _, b in parts]
    held_default = [replay(b, base, args.window) for _, b in parts]
    poor = res.verdict == "poor"
    write = not poor or args.accept_poor
    if write:
        save_plant_file(res.params, args.out, comment=f"identified by cartpole-mj identify from "
                        f"{', '.join(str(r) for r in args.recordings)}")
    out = res.as_dict()
    out["held_out"] = {"rms_theta": sum(h.rms_theta for h in held) / len(held),
                       "rms_x_c": sum(h.rms_x_c for h in held) / len(held),
                       "base_rms_theta": sum(h.rms_theta for h in held_default) / len(held),
                       "base_rms_x_c": sum(h.rms_x_c for h in held_default) / len(held)}
    out["plant_file"] = str(args.out) if write else None
    if not write:
        out["plant_file_reason"] = "poor model, not written (--accept-poor writes it)"
    if args.figure is not None:
        _figure(parts[0][1], res.params, base, args.figure)
        out["figure"] = str(args.figure)
    code = EXIT_POOR_MODEL if poor and not args.accept_poor else 0
    verdict = (f"verdict: {res.verdict}: residual {res.noise_ratio:.3g} x the noise floor (theta "
               f"{res.noise_theta:.3g} rad, x_c {res.noise_x_c:.3g} m; poor above {POOR_RATIO:g} x)"
               + (f"; the force limit's own fit on the saturated windows {res.saturated_ratio:.3g} x"
                  if math.isfinite(res.saturated_ratio) else ""))
    if code:
        print(f"cartpole-mj: error: identify: poor model ({verdict}); plant file {args.out} not written "
              "(--accept-poor writes it)", file=sys.stderr)
    if args.json:
        print(dumps(out))
        return code
    print(f"identified from {len(recs)} recording(s): {res.windows} windows of {res.window:g} s "
          f"(Ts = {res.control_period:g} s" + (f"; {res.windows} of {res.windows_available} windows, evenly "
                                               "spread" if res.windows < res.windows_available else "") + ")")
    st = res.structure
    print(f"  structure: {st['inner_loop'].upper()} loop, actuation delay "
          f"{st['actuation_delay'] * 1e3:.4g} ms "
          f"(criterion: {st['criterion']})")
    for c in st["candidates"]:
        print(f"    {c['inner_loop']:<2} delay {c['actuation_delay'] * 1e3:6.4g} ms   "
              f"{c['windows']:>3} windows   "
              f"RSS {c['rss']:.6g}   k {c['k']}   BIC {c['bic']:.6g}"
              + ("   (stopped early: decided behind)" if c.get("stopped_early") else ""))
    other = st.get("other_loop")
    if other:
        how = ("fitted on every window" if other["fitted_on_every_window"] else
               f"not fitted further: above {other['ratio']:g} x the first's")
        print(f"  other loop {other['loop'].upper()}: its delay scan left RSS {other['scan_rss']:.6g} on "
              f"the scan windows against {other['first_scan_rss']:.6g} ({how})")
    if st.get("force_limit") and st["inner_loop"] == "pi":
        print(f"  force_limit: {st['force_limit']['note']}")
    if res.scale == "relative":
        print(f"  scale: RELATIVE (m_c = {res.params.m_c:g} assumed, not measured): masses, kv, ki, dampings "
              "and frictions below are relative to it; give --mc or --base-plant-file for absolute values")
    else:
        print(f"  scale: m_c = {res.params.m_c:g} kg (given)")
    ln = res.length
    if ln:
        conv = ", ".join(ln["fixed_by_convention"]) or "nothing"
        print(f"  length: l = {ln['l']:.6g} m, {ln['source']}; fixed by convention: {conv} ({ln['note']})")
    for k, v in res.estimates.items():
        weak = "   (weak: rel_sigma > 0.05, not well excited)" if res.rel_sigma[k] > 0.05 else ""
        print(f"  {k:<16} = {v:.6g}   95 % [{res.ci_low[k]:.6g}, {res.ci_high[k]:.6g}]{weak}")
    if res.delay_scan:
        print(f"  actuation_delay  = {res.params.actuation_delay:.6g} s   (scan cost: "
              + ", ".join(f"{k}: {v:.4g}" for k, v in res.delay_scan.items()) + ")")
    print("  identifiable combinations (absolute, 95 % interval):")
    from cartpole_mj.sysid.combinations import COMBINATIONS

    for k, (v, lo, hi) in res.combinations.items():
        ci = (f"[{lo:.6g}, {hi:.6g}]" if math.isfinite(lo) and math.isfinite(hi) else
              "unbounded (the recording does not determine it)")
        print(f"    {k:<27} = {v:.6g} {COMBINATIONS.get(k, '')}   95 % {ci}")
    print(f"  residual rms_theta = {res.rms_theta:.3g} rad   rms_x_c = {res.rms_x_c:.3g} m   (worst window "
          f"{max(res.window_rms_theta):.3g} rad)")
    h = out["held_out"]
    print(f"  held-out (last 25 %): rms_theta = {h['rms_theta']:.3g} rad "
          f"(base plant {h['base_rms_theta']:.3g})   rms_x_c = {h['rms_x_c']:.3g} m "
          f"(base {h['base_rms_x_c']:.3g})")
    print(f"  {verdict}" + ("   (POOR MODEL: the residual is far above the noise)" if poor else ""))
    if write:
        print(f"wrote {args.out}")
    return code


def _check_before_fit(args: argparse.Namespace, recs: list[dict], base, fields: tuple[str, ...] | None,
                      delay: bool) -> list[tuple[dict, dict]]:
    """Every input check before any fit: each recording's physical sense (for the base plant's track
    and limits), its fitting part against the window and the delay lead, its held-out part against
    the replays (and the figure's 1-s windows) with every candidate delay. Returns the parts."""
    import dataclasses

    from cartpole_mj.core.params import ParameterError
    from cartpole_mj.sysid.identify import MAX_DELAY, _delay_periods, check_identify, split_recording
    from cartpole_mj.sysid.recording import check_recording, count_windows
    from cartpole_mj.sysid.replay import check_replay

    parts = []
    for path, cols in zip(args.recordings, recs, strict=True):
        check_recording(cols, base, source=str(path))
        head, tail = split_recording(cols)
        check_recording(head, base, source=f"{path} (fitting part, first 75 %)")
        check_recording(tail, base, source=f"{path} (held-out part, last 25 %)")
        parts.append((head, tail))
    periods = (tuple(range(args.max_delay_periods + 1)) if delay else ()) if fields is not None else None
    check_identify([a for a, _ in parts], base, fields, args.window, periods)
    for path, (_, tail) in zip(args.recordings, parts, strict=True):
        ts = check_recording(tail, base).control_period
        own = _delay_periods(base, ts) or 0
        if fields is None:  # the default scan, in physics timesteps: the longest one in whole periods
            steps = round(MAX_DELAY / base.timestep)
            delay, args.max_delay_periods = True, -(-steps // round(ts / base.timestep))
        candidates = sorted(set(range(args.max_delay_periods + 1) if delay else ()) | {own})
        for d in candidates:
            try:
                check_replay(tail, dataclasses.replace(base, actuation_delay=d * ts), args.window)
            except ParameterError as exc:
                raise ParameterError(exc.field, f"{exc.message} (held-out part, last 25 % of {path}, "
                                     "checked before the fit)") from exc
        if args.figure is not None and path == args.recordings[0]:
            count_windows(check_recording(tail, base), 1.0, max(candidates),
                          f"the held-out part of {path} for --figure (1-s windows)")
    return parts


def _figure(cols: dict, params, base, path: Path) -> None:
    """Prediction vs recording on the held-out part, windows of the replay (one open-loop run each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from cartpole_mj.sysid.identify import _delay_periods, _rollout, _windows
    from cartpole_mj.sysid.replay import recording_period

    ts = recording_period(cols, base)  # checked for the base plant's track and limits, as the fit was
    lead = max(_delay_periods(p, ts) or 0 for p in (params, base))
    win = _windows([cols], 1.0, lead, base)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    t = (lead + np.arange(len(win.theta0))[:, None] * win.n + np.arange(1, win.n + 1)[None, :]) * win.ts
    for label, p, style in (("identified", params, "-"), ("base plant", base, ":")):
        e0 = _windows([cols], 1.0, lead, p).e0
        th, xc = _rollout([p] * len(win.theta0), win, win.theta0, win.x0, win.w0, win.v0, e0)
        for j in range(len(win.theta0)):
            color = "C1" if style == "-" else "C2"
            axes[0].plot(t[j], th[j], style, color=color, label=label if j == 0 else None)
            axes[1].plot(t[j], xc[j], style, color=color)
    axes[0].plot(t.ravel(), win.theta.ravel(), ".", ms=1.5, color="C0", label="recording")
    axes[1].plot(t.ravel(), win.x.ravel(), ".", ms=1.5, color="C0")
    axes[0].set_ylabel("theta [rad]")
    axes[1].set_ylabel("x_c [m]")
    axes[1].set_xlabel("t [s] (held-out segment; 1-s open-loop windows)")
    axes[0].legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
