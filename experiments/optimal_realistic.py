"""Summarise the optimal law's realistic-envelope sweeps (issue 23, item 3) as markdown tables.

    cartpole-mj sweep experiments/sweeps/optimal_realistic.toml --out sweeps/optimal_realistic --workers 2
    cartpole-mj sweep experiments/sweeps/optimal_realistic_p.toml --out sweeps/optimal_realistic_p --workers 2
    python experiments/optimal_realistic.py sweeps/optimal_realistic sweeps/optimal_realistic_p

Each row of the specs designs its own plan (``design = "plant"``). Prints, per sweep directory, the
share of runs stabilised (the sweep's ``success``), the time to stabilise (median, max), the
stabiliser entries per run, the peak ``|x_c|`` and the end-stop contacts, then one line per run.
"""

from __future__ import annotations

import argparse

import numpy as np

from cartpole_mj.sweep.rows import load_columns

COLUMNS = ("run_id", "inner_loop", "kv", "ki", "force_limit", "m_p", "m_c", "m_rod", "r1", "rail_friction",
           "hinge_friction", "actuation_delay", "measurement_delay", "noise_theta", "success",
           "time_to_stabilize", "n_switches_to_stabilizer", "max_abs_x_c", "end_stop_contacts", "error")


def _fmt(v: object) -> str:
    if isinstance(v, float | np.floating):
        return "-" if not np.isfinite(v) else f"{v:.4g}"
    return str(v)


def summary(out: str) -> str:
    c = load_columns(out)
    n = len(c["run_id"])
    ok = np.asarray(c["success"], dtype=bool)
    t = np.asarray(c["time_to_stabilize"], dtype=float)[ok]
    entries = np.asarray(c["n_switches_to_stabilizer"], dtype=float)
    lines = [f"**{out}**: {int(ok.sum())}/{n} stabilised ({100.0 * ok.mean():.1f} %); time to stabilise "
             f"median {np.median(t):.3f} s, max {np.max(t):.3f} s (stabilised runs); stabiliser entries "
             f"median {np.median(entries):.0f}, max {np.max(entries):.0f}; peak |x_c| max "
             f"{np.nanmax(c['max_abs_x_c']):.3f} m; runs with end-stop contact "
             f"{int(np.sum(np.asarray(c['end_stop_contacts']) > 0))}", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for i in range(n):
        lines.append("| " + " | ".join(_fmt(c[k][i]) for k in COLUMNS) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="+", help="sweep output directories")
    for out in ap.parse_args().out:
        print(summary(out))
        print()


if __name__ == "__main__":
    main()
