"""Thesis swing-up vs energy pumping, each handing over to a stabiliser (issue 13 item 4).

Three tables, every number computed here:

``default``
    the default MuJoCo plant (default limits and track), from the thesis start
    ``(pi, 0, pi/180, 0)`` and from the exact hanging rest: the thesis scheme (law (4.12)+(4.15),
    thesis gates, PID-PBC), the robust preset (``--robust``: thesis law with adaptive ``Ebar*``,
    basin selector, LQR) and ``--swingup energy-pumping`` (basin selector, LQR). Columns: time to
    stabilise (``time_to_stabilize``: the first time from which the stabiliser stays active to the
    end), peak ``|x_c|``, ``|v_bar|``, ``|F|`` over the run and the score (stabilised at the end).
``grid``
    the robust-handover grid (108 plants: kv, m_p, m_c, r1, r2; nominal design; 20 s from the
    thesis start) with ``swingup = "energy-pumping"`` (experiments/sweeps/fast_swingup_grid.toml)
    and ``swingup = "optimal"`` (experiments/sweeps/optimal_swingup_grid.toml), beside the thesis
    and robust rows of docs/results/robust_grid.csv (experiments/robust_study.py).
``dmc``
    dm_control's cartpole-swingup, seeds 0..N-1: the thesis law (default design search), energy
    pumping and the optimal law, all behind the basin selector of the suite pole (PID-PBC, LQR,
    IDA-PBC); peak ``|x_c|``, ``|v_bar|``, ``|F|`` over the episodes.

    python experiments/fast_swingup.py                 # default + dmc (10 seeds)
    python experiments/fast_swingup.py grid            # both 108-plant grids (~2-3 min, resumable)
    python experiments/fast_swingup.py --quick         # CI version (tests/experiments/test_fast_swingup.py)
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.compose.simulate import THESIS_X0, RunConfig, simulate
from cartpole_mj.core.coords import ExplicitState

REPO = Path(__file__).resolve().parents[1]
SPECS = REPO / "experiments" / "sweeps"
STARTS = {"thesis start": THESIS_X0, "hanging rest": THESIS_X0._replace(theta_dot=0.0)}
LAWS = {"thesis": {"swingup_law": "thesis"},
        "thesis --robust": {"swingup_law": "thesis", "robust": True},
        "energy-pumping": {"swingup_law": "energy-pumping"}}


def measure(law: str, x0: ExplicitState, duration: float = 20.0) -> dict[str, Any]:
    """One full run (selector + swing-up + stabiliser) on the default MuJoCo plant."""
    kw = LAWS[law]
    if kw["swingup_law"] == "thesis" and not kw.get("robust") and x0.theta_dot == 0.0:
        return {"law": law, "tts": None, "note": "cannot start (Assumption 4.1)"}
    res = simulate(RunConfig(duration=duration, x0=x0, **kw))
    m = res.metrics
    return {"law": law, "tts": m["time_to_stabilize"], "switch": m["switch_time"], "x_c": m["max_abs_x_c"],
            "v_bar": m["max_abs_velocity_command"], "force": m["max_abs_force"],
            "stabilized": m["stabilized"],
            "stabilizer": res.scheme.stabilizer.name, "note": ""}


def _f(v: Any, fmt: str = ".3f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def default_table(duration: float = 20.0) -> list[str]:
    """Markdown rows of the default-plant table."""
    lines = ["| law | start | stabiliser | time to stabilise [s] | peak abs x_c [m] | "
             "peak abs v_bar [m/s] | peak abs F [N] | stabilised |", "|" + "---|" * 8]
    for law in LAWS:
        for start, x0 in STARTS.items():
            r = measure(law, x0, duration)
            if r["note"]:
                lines.append(f"| {law} | {start} | | {r['note']} | | | | no |")
                continue
            lines.append(f"| {law} | {start} | {r['stabilizer']} | {_f(r['tts'])} | "
                         f"{_f(r['x_c'])} | {_f(r['v_bar'])} | {_f(r['force'], '.2f')} | "
                         f"{'yes' if r['stabilized'] else 'no'} |")
    return lines


def grid_table(out: Path, workers: int, quick: bool) -> list[str]:
    """The 108-plant grid with energy pumping and the optimal law (resumable), beside the published
    thesis/robust rows; the peak ``|v_bar|`` and ``|F|`` columns are not in the published CSV (blank)."""
    from cartpole_mj.sweep import load_columns, load_spec, run_sweep

    sys.path.insert(0, str(REPO / "experiments"))
    from robust_study import group_rows

    laws = {"energy-pumping": "fast_swingup_grid"} if quick else {
        "energy-pumping": "fast_swingup_grid", "optimal": "optimal_swingup_grid"}
    rows, walls = [], []
    for law, name in laws.items():
        spec = load_spec(SPECS / f"{name}.toml")
        if quick:
            spec = spec.shrink(per_axis=1, duration=10.0, sample_n=2)
        res = run_sweep(spec, out / name, workers=workers, resume=True, progress=not quick, quiet=True,
                        maps=False)
        cols = load_columns(out / name)
        cols["law"] = np.array([law] * len(cols["success"]))
        row = group_rows(cols, ("law",))[0]
        row["max_peak_abs_v_bar_m_s"] = round(float(np.max(cols["max_abs_v_bar"])), 3)
        row["max_peak_abs_F_N"] = round(float(np.max(cols["max_abs_force"])), 2)
        row["end_stop_contact"] = int(np.sum(cols["max_abs_x_c"] >= cols["track_half_length"]))
        rows.append(row)
        walls.append(f"{law}: {res.wall_time_s:.1f} s for {res.n_runs} runs")
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    published = REPO / "docs" / "results" / "robust_grid.csv"
    if not quick and published.exists():
        with published.open() as fh:
            for r in csv.DictReader(fh):
                if r["scheme"] == "explicit":
                    law = "thesis --robust" if r["robust"] == "True" else "thesis"
                    lines.append("| " + " | ".join([law] + [r.get(k, "") for k in keys[1:]]) + " |")
    lines.append("wall time " + "; ".join(walls))
    return lines


def dmc_table(seeds: int, candidates: int = 120, refine: int = 120,
              laws: tuple[str, ...] = ("thesis", "energy-pumping", "optimal")) -> list[str]:
    """dm_control cartpole-swingup: suite return and the same columns (peaks from the episodes)."""
    from cartpole_mj.envs.score import score
    from cartpole_mj.envs.suite_design import design_for_suite
    from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum

    env = load_suite("swingup", 0)
    pendulum = suite_pendulum(env.physics)
    env.close()
    combos = [("explicit", "pid-pbc"), ("explicit", "lqr"), ("explicit", "ida-pbc")]
    lines = ["| law | stabiliser | return (mean +- std) | min | t_up [s] | t_switch [s] | caught | "
             "upright bound | peak abs x_c [m] | peak abs v_bar [m/s] | peak abs F [N] |", "|" + "---|" * 11]
    for law in laws:
        thesis = law == "thesis"
        design = design_for_suite(pendulum, candidates=candidates if thesis else 0,
                                  refine=refine if thesis else 0)
        for r in score("swingup", seeds, design, combos, swingup_law=law):
            s = r["return"]
            lines.append(f"| {law} | {r['stabilizer']} | {s['mean']:.1f} +- {s['std']:.1f} | "
                         f"{s['min']:.1f} | {_f(r['t_upright'], '.2f')} | {_f(r['t_switch'], '.2f')} | "
                         f"{r['reached']}/{r['seeds']} | {r['upright_bound']['mean']:.1f} | "
                         f"{r['max_abs_x']:.2f} | {r['max_abs_v_bar']:.2f} | {r['max_abs_force']:.2f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tables", nargs="*", choices=("default", "grid", "dmc"), default=["default", "dmc"])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--out", type=Path, default=REPO / "sweeps")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--quick", action="store_true", help="CI version: short runs, 1 seed, tiny grid")
    args = p.parse_args(argv)
    tables = args.tables or ["default", "dmc"]
    for name in tables:
        print(f"## {name}")
        if name == "default":
            lines = default_table(6.0 if args.quick else 20.0)
        elif name == "grid":
            lines = grid_table(args.out, args.workers, args.quick)
        else:
            lines = dmc_table(1 if args.quick else args.seeds, *((4, 2) if args.quick else (120, 120)))
        print("\n".join(lines), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
