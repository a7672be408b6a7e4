"""Issue 10 evidence: thesis scheme vs the robust preset (basin selector + adaptive Ebar*).

Usage::

    python experiments/robust_study.py                   # every study, full size, --workers 1
    python experiments/robust_study.py grid noise        # some of them
    python experiments/robust_study.py basin             # the basin figures only
    python experiments/robust_study.py --quick --out /tmp/robust   # CI size (its test)

Studies (specs ``experiments/sweeps/robust_<study>.toml``):

``grid``
    108 plants (kv 100 / 1000 / 10 000 N s/m, m_p 0.05 / 0.3 / 1 kg, m_c 0.5 / 2 kg, plant r1 0 /
    0.04 / 0.08, r2 0 / 5 N s/m; design nominal, r1 = 0.0276), both schemes, thesis and robust.
``random``
    the robust preset on 200 random plants inside the same ranges (kv log-uniform).
``pbc``
    the robust preset with PID-PBC / IDA-PBC behind the basin selector instead of LQR (grid plants).
``noise``
    the sensing / delay settings of study 3 on the full scheme from the thesis start.
``catch``
    study 3's settings (start 5 deg from the upright) with the selector running: thesis vs robust.
``rest``
    the robust preset from the exact hanging rest on the corners of the grid.
``basin``
    the (theta, theta_dot) slice of the basins of LQR and PID-PBC (x_c = x_c_dot = 0, nominal SNF)
    with the thesis gates and the robust preset's levels drawn on it.

Full runs write ``docs/results/robust_<study>.csv`` (one row per group) and
``docs/figures/robust/*.png``; raw results stay in ``--out`` (default ``sweeps/``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.sweep import load_columns, load_spec, run_sweep

REPO = Path(__file__).resolve().parents[1]
SPECS = REPO / "experiments" / "sweeps"
STUDIES = ("grid", "random", "pbc", "noise", "catch", "rest", "basin")
GROUPS = {"grid": ("robust", "scheme"), "noise": ("robust", "scheme", "noise_theta", "delay_ms"),
          "rest": ("scheme",), "random": ("scheme",), "pbc": ("stabilizer",),
          "catch": ("robust", "noise_theta", "delay_ms")}
LATE_WINDOW = 5.0
"""A run 'loses the pendulum' if it is in swing-up at any time of the final 5 s after a catch."""


def group_rows(cols: dict[str, np.ndarray], keys: tuple[str, ...]) -> list[dict[str, Any]]:
    """Success rate, time to stabilise, peak |x_c| and late losses per group of ``keys``."""
    n = len(cols["success"])
    combos = sorted({tuple(cols[k][i] for k in keys) for i in range(n)}, key=str)
    out = []
    for combo in combos:
        m = np.ones(n, dtype=bool)
        for k, v in zip(keys, combo, strict=True):
            m &= cols[k] == v
        ok = cols["success"][m].astype(bool)
        tts = cols["time_to_stabilize"][m]
        caught = np.isfinite(cols["switch_time"][m])
        late = caught & ~(np.isfinite(tts) & (tts <= cols["duration"][m] - LATE_WINDOW))
        row = {k: (v.item() if hasattr(v, "item") else v) for k, v in zip(keys, combo, strict=True)}
        row.update({
            "runs": int(m.sum()), "success_pct": round(100.0 * ok.mean(), 1),
            "median_time_to_stabilize_s": round(float(np.median(tts[ok])), 3) if ok.any() else math.nan,
            "max_time_to_stabilize_s": round(float(np.max(tts[ok])), 3) if ok.any() else math.nan,
            "median_peak_abs_x_c_m": round(float(np.median(cols["max_abs_x_c"][m])), 3),
            "max_peak_abs_x_c_m": round(float(np.max(cols["max_abs_x_c"][m])), 3),
            "returns_to_swingup": int(np.sum(cols["n_switches_to_swingup"][m] > 0)),
            "lost_after_catch_final_5s": int(late.sum()),
            "errors": int(np.sum(cols["error"][m] != "")),
        })
        out.append(row)
    return out


def _table(rows: list[dict[str, Any]]) -> list[str]:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    return lines


def run_grid_study(name: str, out: Path, workers: int, quick: bool, docs: bool) -> list[str]:
    """Run ``robust_<name>.toml`` (resumable) and return its table as markdown lines."""
    spec = load_spec(SPECS / f"robust_{name}.toml")
    if quick:  # the first value of each numeric axis, every value of the boolean / string axes
        small = spec.shrink(per_axis=1, duration=10.0, sample_n=2)
        grid = {k: (spec.grid[k] if isinstance(spec.grid[k][0], bool) else v) for k, v in small.grid.items()}
        spec = dataclasses.replace(small, grid=grid)
    res = run_sweep(spec, out / f"robust_{name}", workers=workers, resume=True, progress=not quick,
                    quiet=True, maps=False)
    cols = load_columns(out / f"robust_{name}")
    rows = group_rows(cols, GROUPS[name])
    if docs:
        path = REPO / "docs" / "results" / f"robust_{name}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return [*_table(rows), f"wall time {res.wall_time_s:.1f} s for {res.n_runs} runs"]


def basin_figure(stabilizer: str, path: Path, n: int = 41, duration: float = 6.0) -> list[str]:
    """(theta, theta_dot) slice of the basin (x_c = x_c_dot = 0, nominal SNF) with both gate sets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cartpole_mj.compose.basin import quadratic_form, run_samples
    from cartpole_mj.compose.registry import DesignSpec, make_stabilizer
    from cartpole_mj.compose.robust import PRESET_DELAY_MS, preset_basin, robust_selector
    from cartpole_mj.core.params import PlantParams, SelectorThresholds

    spec = DesignSpec()
    params = PlantParams()
    est = preset_basin(stabilizer, spec.physical, tuple(spec.Q), spec.R, params.velocity_limit,
                       params.acceleration_limit)
    sel = robust_selector(est)
    th = np.radians(np.linspace(-40.0, 40.0, n))
    w = np.linspace(-4.0, 4.0, n)
    TH, W = np.meshgrid(th, w)
    x0 = np.column_stack([TH.ravel(), np.zeros(TH.size), W.ravel(), np.zeros(TH.size)])
    law = make_stabilizer(stabilizer, spec)
    ok, _ = run_samples(law, stabilizer, "explicit", "snf", params, spec.physical, x0,
                        np.zeros(TH.size), duration, 0.001, PRESET_DELAY_MS, math.inf,
                        np.asarray(est.P))
    V = quadratic_form(est.P, (TH, 0.0 * TH, W, 0.0 * TH))
    fig, ax = plt.subplots(figsize=(7.0, 5.0))
    ax.pcolormesh(np.degrees(TH), W, ok.reshape(TH.shape).astype(float), cmap="RdYlGn", vmin=0, vmax=1,
                  shading="nearest", alpha=0.8)
    t = SelectorThresholds()
    e, r = math.degrees(t.theta_enter), t.theta_dot_enter
    ax.plot([-e, e, e, -e, -e], [-r, -r, r, r, -r], "k-", lw=1.5, label="thesis entry (5 deg, 0.4 rad/s)")
    for s in (-1, 1):
        ax.axvline(s * math.degrees(t.theta_exit), color="k", ls="--", lw=1.0,
                   label="thesis exit (30 deg)" if s > 0 else None)
    ax.contour(np.degrees(TH), W, V, levels=[sel.c_enter], colors="b", linewidths=2.0)
    ax.contour(np.degrees(TH), W, V, levels=[sel.c_exit], colors="b", linestyles="dashed", linewidths=1.2)
    ax.plot([], [], "b-", lw=2.0, label=f"robust entry e'Pe <= {sel.c_enter:.3g}")
    ax.plot([], [], "b--", lw=1.2, label=f"robust exit e'Pe > {sel.c_exit:.3g}")
    if sel.theta_max < math.radians(40.0):
        for s in (-1, 1):
            ax.axvline(s * math.degrees(sel.theta_max), color="m", ls=":", lw=1.5,
                       label=f"robust theta_max {math.degrees(sel.theta_max):.1f} deg" if s > 0 else None)
    ax.set_xlabel("theta0 [deg] (x_c = x_c_dot = 0)")
    ax.set_ylabel("theta_dot0 [rad/s]")
    ax.set_title(f"{stabilizer}: converged (green) on the nominal SNF, {PRESET_DELAY_MS:g} ms delay")
    ax.legend(loc="upper right", fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    inside_entry = (sel.c_enter >= V) & (np.abs(TH) < sel.theta_max)
    box = (np.abs(TH) <= t.theta_enter + 1e-9) & (np.abs(W) <= t.theta_dot_enter + 1e-9)
    okg = ok.reshape(TH.shape)
    return [f"{stabilizer}: slice points converged {int(okg.sum())}/{okg.size}; inside the robust entry "
            f"level {int(okg[inside_entry].sum())}/{int(inside_entry.sum())} converged; inside the thesis "
            f"entry box {int(okg[box].sum())}/{int(box.sum())}; robust entry covers "
            f"{int(inside_entry.sum())} slice points, the thesis box {int(box.sum())}; "
            f"certified {est.certified:.4g}, exit {sel.c_exit:.4g}, theta_max "
            f"{math.degrees(sel.theta_max):.2f} deg -> {path}"]


def main(argv: list[str] | None = None) -> int:
    """Command line of the studies."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("studies", nargs="*", help=f"any of {', '.join(STUDIES)} (default: all)")
    p.add_argument("--out", type=Path, default=REPO / "sweeps")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--quick", action="store_true",
                   help="CI size (first value of each numeric axis, 2 samples, 10-s runs)")
    args = p.parse_args(argv)
    for name in args.studies:
        if name not in STUDIES:
            p.error(f"unknown study {name!r}; choose from {', '.join(STUDIES)}")
    for name in args.studies or STUDIES:
        print(f"== {name}")
        if name == "basin":
            fig_dir = args.out / "robust_basin"
            for stab in (("lqr",) if args.quick else ("lqr", "pid-pbc")):
                lines = basin_figure(stab, fig_dir / f"robust_basin_{stab}.png",
                                     n=11 if args.quick else 41, duration=3.0 if args.quick else 6.0)
                if not args.quick:
                    dest = REPO / "docs" / "figures" / "robust"
                    dest.mkdir(parents=True, exist_ok=True)
                    shutil.copy(fig_dir / f"robust_basin_{stab}.png", dest)
                print("\n".join(lines))
            continue
        for line in run_grid_study(name, args.out, args.workers, args.quick, docs=not args.quick):
            print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
