"""The four shipped sweep studies of issue 5: run them and write their maps and CSV summaries.

Usage::

    python experiments/sweep_studies.py                 # all four, full size, outputs into docs/
    python experiments/sweep_studies.py basin --workers 2
    python experiments/sweep_studies.py --quick --out /tmp/studies   # CI size, nothing into docs/

Full runs write ``docs/figures/sweeps/<study>_*.png`` and ``docs/results/sweeps_<study>.csv``;
the raw results stay in ``--out`` (default ``sweeps/``). Specs: ``experiments/sweeps/<study>.toml``.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.core.params import SelectorThresholds
from cartpole_mj.sweep import load_columns, load_spec, run_sweep
from cartpole_mj.sweep.report import map_cells, plot_map, plot_metric, summary_csv

REPO = Path(__file__).resolve().parents[1]
SPECS = REPO / "experiments" / "sweeps"
STUDIES = ("r1_ebar", "kv_mass", "noise_delay", "basin")
QUICK = {"r1_ebar": (2, 6.0), "kv_mass": (2, 6.0), "noise_delay": (2, 2.0), "basin": (3, 2.0)}
"""Values per numeric axis and duration [s] of the CI-size version of each study."""


def _gate_overlay(cells: dict[str, Any], ax: Any) -> None:
    """Selector gates of Fig. 4.12 on a (theta0, theta_dot0) map, in cell coordinates."""
    th = SelectorThresholds()
    xs = np.array([float(v) for v in cells["x_labels"]])
    ys = np.array([float(v) for v in cells["y_labels"]])

    def fx(v: float) -> float:
        return float(np.interp(v, xs, np.arange(xs.size)))

    def fy(v: float) -> float:
        return float(np.interp(v, ys, np.arange(ys.size)))

    x0, x1 = fx(-th.theta_enter), fx(th.theta_enter)
    y0, y1 = fy(-th.theta_dot_enter), fy(th.theta_dot_enter)
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="k", lw=1.5, label="entry gates")
    for s in (-1, 1):
        ax.axvline(fx(s * th.theta_exit), color="k", ls="--", lw=1.0)


def _basin_checks(cols: dict[str, np.ndarray]) -> list[str]:
    """Do the entry gates (and the region inside the exit gate at rest) lie in each basin?"""
    th = SelectorThresholds()
    lines = []
    for stab in np.unique(cols["stabilizer"]):
        m = cols["stabilizer"] == stab
        theta, rate, ok = cols["theta0"][m], cols["theta_dot0"][m], cols["success"][m].astype(bool)
        in_gate = ((np.abs(theta) <= th.theta_enter + 1e-4)
                   & (np.abs(rate) <= th.theta_dot_enter + 1e-9))
        at_rest_inside_exit = (np.abs(theta) < th.theta_exit) & (rate == 0.0)
        rest = rate == 0.0
        order = np.argsort(np.abs(theta[rest]))
        th_sorted, ok_sorted = np.abs(theta[rest])[order], ok[rest][order]
        n_ok = int(np.argmin(ok_sorted)) if not ok_sorted.all() else ok_sorted.size
        widest = math.degrees(float(th_sorted[n_ok - 1])) if n_ok else 0.0
        lines.append(f"{stab}: entry-gate grid points stabilised {int(ok[in_gate].sum())}/"
                     f"{int(in_gate.sum())}; at rest with |theta| < 30 deg "
                     f"{int(ok[at_rest_inside_exit].sum())}/{int(at_rest_inside_exit.sum())}; "
                     f"every |theta0| stabilised at rest up to "
                     f"{widest:.1f} deg; "
                     f"basin share of the grid {ok.mean() * 100:.1f} %")
    return lines


def run_study(name: str, out: Path, workers: int | None, quick: bool, docs: bool) -> list[str]:
    """Run one study; return its summary lines."""
    spec = load_spec(SPECS / f"{name}.toml")
    if quick:
        per_axis, duration = QUICK[name]
        spec = spec.shrink(per_axis=per_axis, duration=duration)
    res = run_sweep(spec, out / name, workers=workers, resume=True, progress=not quick, quiet=True,
                    maps=True)
    store_cols = load_columns(out / name)
    lines = list(res.summary)
    figures = list(res.maps)
    if name == "basin":
        lines += _basin_checks(store_cols)
        figures = []
        for stab in np.unique(store_cols["stabilizer"]):
            sub = {k: v[store_cols["stabilizer"] == stab] for k, v in store_cols.items()}
            cells = map_cells(sub, "theta0", "theta_dot0", tuple(spec.grid))
            figures.append(plot_map(cells, out / name / "maps" / f"basin_{stab}_gates.png",
                                    f"basin of attraction, {stab} (box: entry gates, dashed: exit "
                                    "gate)", overlay=lambda ax, c: _gate_overlay(c, ax)))
    if name == "r1_ebar":
        figures.append(plot_metric(store_cols, "r1", "Ebar_star", "reached_orbit",
                                   out / name / "maps" / "r1_ebar_reached_orbit.png",
                                   "swing-up reached the homoclinic orbit (max Ebar >= -0.05)",
                                   tuple(spec.grid), "fraction of runs", "RdYlGn", 0.0, 1.0))
        figures.append(plot_metric(store_cols, "r1", "Ebar_star", "max_Ebar",
                                   out / name / "maps" / "r1_ebar_max_Ebar.png",
                                   "largest new energy Ebar reached [J/kg]", tuple(spec.grid),
                                   "max Ebar"))
    if name == "kv_mass":
        for y in ("m_p", "m_c"):
            figures.append(plot_metric(store_cols, "kv", y, "swingup_cert_violation",
                                       out / name / "maps" / f"kv_mass_cert_{y}.png",
                                       f"swing-up periods with dU/dt > 0 (kv x {y})",
                                       tuple(spec.grid), "fraction of swing-up periods", "magma_r",
                                       0.0, 1.0))
    if docs:
        fig_dir = REPO / "docs" / "figures" / "sweeps"
        fig_dir.mkdir(parents=True, exist_ok=True)
        for f in figures:
            shutil.copy(f, fig_dir / f.name)
        keys = tuple(k for k in spec.grid)
        summary_csv(store_cols, keys, REPO / "docs" / "results" / f"sweeps_{name}.csv")
    lines.append(f"wall time {res.wall_time_s:.1f} s for {res.n_runs} runs")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Command line of the studies."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("studies", nargs="*", help=f"any of {', '.join(STUDIES)} (default: all)")
    p.add_argument("--out", type=Path, default=REPO / "sweeps")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--quick", action="store_true", help="CI size (2 values per axis, short runs)")
    args = p.parse_args(argv)
    for name in args.studies:
        if name not in STUDIES:
            p.error(f"unknown study {name!r}; choose from {', '.join(STUDIES)}")
    for name in args.studies or STUDIES:
        print(f"== {name}")
        for line in run_study(name, args.out, args.workers, args.quick, docs=not args.quick):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
