"""Summarise the optimal law's realistic-envelope sweeps (issue 23, item 3) as markdown tables.

    cartpole-mj sweep experiments/sweeps/optimal_realistic.toml --out sweeps/optimal_realistic --workers 2
    cartpole-mj sweep experiments/sweeps/optimal_realistic_p.toml --out sweeps/optimal_realistic_p --workers 2
    python experiments/optimal_realistic.py sweeps/optimal_realistic sweeps/optimal_realistic_p [--csv DIR]

Each row of the specs designs its own plan (``design = "plant"``). Prints, per sweep directory, the
share of runs stabilised (the sweep's ``success``), the time to stabilise (median, max), the
stabiliser entries per run, the peak ``|x_c|`` and the end-stop contacts, then one line per run, and
last the same over all directories together. ``--csv DIR``: the per-run table of each directory as
``DIR/<directory name>.csv``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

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


def overall(outs: list[str]) -> str:
    """One line over every run of ``outs``: stabilised, time to stabilise, entries, end-stop contacts."""
    cols = [load_columns(o) for o in outs]
    ok = np.concatenate([np.asarray(c["success"], dtype=bool) for c in cols])
    t = np.concatenate([np.asarray(c["time_to_stabilize"], dtype=float) for c in cols])[ok]
    entries = np.concatenate([np.asarray(c["n_switches_to_stabilizer"], dtype=float) for c in cols])
    contact = np.concatenate([np.asarray(c["end_stop_contacts"]) > 0 for c in cols])
    return (f"**all**: {int(ok.sum())}/{len(ok)} stabilised ({100.0 * ok.mean():.1f} %); time to stabilise "
            f"median {np.median(t):.3f} s, max {np.max(t):.3f} s; stabiliser entries median "
            f"{np.median(entries):.0f}, at most 3 in {100.0 * np.mean(entries <= 3):.1f} % of runs; "
            f"runs with end-stop contact {int(contact.sum())}")


def write_csv(out: str, path: Path) -> None:
    c = load_columns(out)
    lines = [",".join(COLUMNS)] + [",".join(_fmt(c[k][i]) for k in COLUMNS) for i in range(len(c["run_id"]))]
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="+", help="sweep output directories")
    ap.add_argument("--csv", type=Path, help="write each directory's runs to CSV/<name>.csv")
    args = ap.parse_args()
    for out in args.out:
        print(summary(out))
        print()
        if args.csv:
            write_csv(out, args.csv / f"{Path(out).name}.csv")
    print(overall(args.out))


if __name__ == "__main__":
    main()
