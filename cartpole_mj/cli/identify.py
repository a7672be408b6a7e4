"""``cartpole-mj identify``: fit plant parameters to recordings; write a plant file."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cartpole_mj.cli._args import (
    add_plant_options,
    bounded_int,
    check_output_file,
    plant_params_from,
    positive_float,
)

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    from cartpole_mj.sysid.identify import DEFAULT_FIT, FITTABLE

    p = sub.add_parser("identify", help="fit plant parameters to recordings (positions + v_bar); write a "
                       "plant file", description="Least squares over windowed MuJoCo rollouts "
                       "(cartpole_mj.sysid.identify): fits --fit fields of the base plant to the first "
                       "75 %% of each recording, reports 95 %% intervals and the residual RMS, and the "
                       "prediction "
                       "error on the held-out last 25 %%.")
    p.add_argument("recordings", type=Path, nargs="+", metavar="RECORDING",
                   help="trajectory files (.parquet / .npz) with t, theta, x_c, v_bar")
    p.add_argument("--out", type=Path, required=True, help="plant file to write (TOML)")
    p.add_argument("--fit", default=",".join(DEFAULT_FIT),
                   help=f"comma-separated fields to fit, of {', '.join(FITTABLE)}, and actuation_delay "
                   f"(scanned over whole control periods); default {','.join(DEFAULT_FIT)}")
    p.add_argument("--max-delay-periods", type=bounded_int(0, 200), default=5,
                   help="largest actuation delay scanned [control periods] (with --fit actuation_delay)")
    p.add_argument("--window", type=positive_float, default=1.0, help="fitting window [s] (default 1)")
    p.add_argument("--figure", type=Path, default=None, help="PNG of prediction vs recording (held-out part)")
    p.add_argument("--base-plant-file", type=Path, default=None, metavar="F",
                   help="plant file whose fields not fitted stay (same as --plant-file)")
    add_plant_options(p)
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.set_defaults(func=_identify)


def _identify(args: argparse.Namespace) -> int:
    from cartpole_mj.core.params import ParameterError
    from cartpole_mj.schema import save_plant_file
    from cartpole_mj.sysid.identify import identify, split_recording
    from cartpole_mj.sysid.replay import load_recording, replay

    check_output_file(args.out, "--out")
    check_output_file(args.figure, "--figure", ".png")
    if args.base_plant_file is not None:
        if args.plant_file is not None:
            raise ParameterError("--base-plant-file", "give --base-plant-file or --plant-file, not both")
        args.plant_file = args.base_plant_file
    base = plant_params_from(args)
    fields = tuple(f.strip() for f in args.fit.split(",") if f.strip())
    delay = "actuation_delay" in fields
    fields = tuple(f for f in fields if f != "actuation_delay")
    recs = [load_recording(r) for r in args.recordings]
    parts = [split_recording(c) for c in recs]
    res = identify([a for a, _ in parts], base, fields, args.window,
                   tuple(range(args.max_delay_periods + 1)) if delay else ())
    held = [replay(b, res.params, args.window) for _, b in parts]
    held_default = [replay(b, base, args.window) for _, b in parts]
    save_plant_file(res.params, args.out, comment=f"identified by cartpole-mj identify from "
                    f"{', '.join(str(r) for r in args.recordings)}")
    out = res.as_dict()
    out["held_out"] = {"rms_theta": sum(h.rms_theta for h in held) / len(held),
                       "rms_x_c": sum(h.rms_x_c for h in held) / len(held),
                       "base_rms_theta": sum(h.rms_theta for h in held_default) / len(held),
                       "base_rms_x_c": sum(h.rms_x_c for h in held_default) / len(held)}
    out["plant_file"] = str(args.out)
    if args.figure is not None:
        _figure(parts[0][1], res.params, base, args.figure)
        out["figure"] = str(args.figure)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"identified from {len(recs)} recording(s): {res.windows} windows of {res.window:g} s "
          f"(Ts = {res.control_period:g} s)")
    for k, v in res.estimates.items():
        weak = "   (weak: rel_sigma > 0.05, not well excited)" if res.rel_sigma[k] > 0.05 else ""
        print(f"  {k:<16} = {v:.6g}   95 % [{res.ci_low[k]:.6g}, {res.ci_high[k]:.6g}]{weak}")
    if res.delay_scan:
        print(f"  actuation_delay  = {res.params.actuation_delay:.6g} s   (scan cost: "
              + ", ".join(f"{k}: {v:.4g}" for k, v in res.delay_scan.items()) + ")")
    print(f"  residual rms_theta = {res.rms_theta:.3g} rad   rms_x_c = {res.rms_x_c:.3g} m   (worst window "
          f"{max(res.window_rms_theta):.3g} rad)")
    h = out["held_out"]
    print(f"  held-out (last 25 %): rms_theta = {h['rms_theta']:.3g} rad "
          f"(base plant {h['base_rms_theta']:.3g})   rms_x_c = {h['rms_x_c']:.3g} m "
          f"(base {h['base_rms_x_c']:.3g})")
    print(f"wrote {args.out}")
    return 0


def _figure(cols: dict, params, base, path: Path) -> None:
    """Prediction vs recording on the held-out part, windows of the replay (one open-loop run each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from cartpole_mj.sysid.identify import _delay_periods, _rollout, _windows
    from cartpole_mj.sysid.replay import recording_period

    ts = recording_period(cols)
    lead = max(_delay_periods(p, ts) or 0 for p in (params, base))
    win = _windows([cols], 1.0, lead)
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
