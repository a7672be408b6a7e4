"""Issue 11 item 5, the findings: dry friction, inner loop and delay against the thesis rig.

Usage::

    python experiments/rig_findings.py                  # every part, full size (--workers 1)
    python experiments/rig_findings.py match sens       # some parts
    python experiments/rig_findings.py --quick --out /tmp/rigfit   # CI size, nothing into docs/

Parts (every number docs/notes/rig_findings.md quotes is printed by one of them):

``match``
    The two rig observations (switch at about 12.6 s with Ebar* = 1.44, Fig. 4.13-4.14; at about
    4.6 s with Ebar* = 2.54, Fig. 6.11-6.12) against the paired sweeps
    ``experiments/sweeps/rig_<family>_fig4.toml`` / ``rig_<family>_fig6.toml`` (families:
    ``friction`` = rail x hinge dry friction x P-loop kv; ``pi`` = PI loop ki x force limit;
    ``delay`` = actuation x measurement delay; ``nudge`` = the initial theta_dot). Writes
    ``docs/results/rig_match_<family>.csv`` (one row per plant: both switch times).
``arrival``
    Why Ebar* = 2.54 does not switch at 4.6 s here: the first arrival at the top (|theta| <= 5 deg)
    over stiffer loops, dry friction and the ideal SNF, from the thesis nudge and from 0.2 rad/s.
``search``
    Two-stage random search for one plant reproducing both (``rig_search_fig6.toml``, then the
    Ebar* = 1.44 configuration on its hits from five nudges); writes ``docs/results/rig_search.csv``.
``band``
    The search the other way round: six plants on the 12.6-s band at Ebar* = 2.54 from 57 nudges
    (0.02-0.30 rad/s); writes ``docs/results/rig_band.csv``.
``sens``
    Sensitivity of the switch time around the points that match one observation: 1-D scans in each
    parameter (the batch sweep engine on specs built here from the matching point).
``cert``
    What dry friction adds to dU/dt of the storage function (4.7) along the swing-up law (4.12) +
    (4.15): the measured dU/dt split into its four terms (damping injection, viscous hinge, dry
    hinge, inner-loop acceleration error), closed to a small residual.
``stuck``
    Sticking at the hanging rest: the hinge friction above which the thesis law stays stuck from a
    nudge theta_dot(0) (bisection on the MuJoCo plant), against the linear estimate.
``cycles``
    Stabilisers near the upright with dry friction (``rig_cycles.toml``): sustained oscillation
    amplitude and period vs friction, and the describing-function estimate.
``sweeps``
    The thesis scheme and the robust preset over rail x hinge dry friction (``rig_success.toml``,
    ``rig_success_pi.toml``); writes ``docs/results/rig_success*.csv``.

Raw sweep results stay in ``--out`` (default ``sweeps/``) and are reused (``resume``).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.analysis.friction import (
    breakaway_friction as linear_breakaway,
)
from cartpole_mj.analysis.friction import (
    continuous_branches as _branches,
)
from cartpole_mj.analysis.friction import (
    describing_function,
    oscillation,
)
from cartpole_mj.analysis.friction import (
    storage_rate_terms as cert_terms,
)
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.sweep import load_columns, load_spec, measure_rows, parse_spec, run_sweep
from cartpole_mj.sweep.report import summary_csv
from cartpole_mj.sweep.spec import SweepSpec

REPO = Path(__file__).resolve().parents[1]
SPECS = REPO / "experiments" / "sweeps"
RESULTS = REPO / "docs" / "results"
PARTS = ("match", "arrival", "search", "band", "sens", "cert", "stuck", "cycles", "sweeps")
FAMILIES = ("friction", "pi", "delay", "nudge")
RIG = {"fig4": 12.6, "fig6": 4.6}
"""The rig's switch times [s]: Fig. 4.13-4.14 (Ebar* = 1.44) and Fig. 6.11-6.12 (Ebar* = 2.54)."""
TOL = 0.5
"""A plant reproduces an observation if its switch time is within +-TOL s of the rig's."""
AXES = ("kv", "rail_friction", "hinge_friction", "inner_loop", "ki", "force_limit", "actuation_delay",
        "measurement_delay", "theta_dot0")
"""The plant / start keys the paired sweeps vary (every other key is the figure's base)."""


# ----------------------------------------------------------------------------------------- engine
def sweep_rows(spec: SweepSpec, out: Path, quick: bool = False) -> list[dict[str, Any]]:
    """Run ``spec`` with the batch sweep engine into ``out/<name>`` (resumed) and return its rows."""
    where = out / (spec.name + ("_quick" if quick else ""))  # a CI-size run never meets a full store
    if quick:
        spec = spec.shrink(per_axis=2)
    run_sweep(spec, where, workers=1, resume=True, progress=False, maps=False, quiet=True)
    cols = load_columns(where)
    n = len(cols["run_id"])
    return [{k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in cols.items()} for i in range(n)]


def spec_of(name: str, base: Mapping[str, Any], grid: Mapping[str, list[Any]], batch_size: int = 64
            ) -> SweepSpec:
    """A sweep spec built in code (same validation as a TOML file)."""
    data = {"sweep": {"name": name, "seed": 45, "batch_size": batch_size, "maps": []},
            "base": dict(base), "grid": {k: list(v) for k, v in grid.items()}}
    spec = parse_spec(data, name)
    spec.validate_all()
    return spec


def rows_with(spec: SweepSpec, measure: Callable[[Any], dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of ``spec`` (batch engine, chunk by chunk) with ``measure(trajectory)`` added to each."""
    return measure_rows(spec, measure)


def write_csv(path: Path, rows: list[dict[str, Any]], keys: Iterable[str]) -> Path:
    """``rows`` restricted to ``keys`` as CSV (floats to 6 significant digits)."""
    keys = list(keys)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(keys)
        for r in rows:
            w.writerow([f"{r[k]:.6g}" if isinstance(r[k], float) else r[k] for k in keys])
    return path


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.6g}"
    return str(v)


# ------------------------------------------------------------------------------------------ match
def paired(family: str, out: Path, quick: bool) -> list[dict[str, Any]]:
    """One row per plant of a family: the axes, both switch times and the miss ``max |t - t_rig|``."""
    sides = {}
    for fig in RIG:
        spec = load_spec(SPECS / f"rig_{family}_{fig}.toml")
        sides[fig] = {tuple(r[k] for k in AXES): r for r in sweep_rows(spec, out, quick)}
    rows = []
    for key, r4 in sides["fig4"].items():
        r6 = sides["fig6"].get(key)
        if r6 is None:
            continue
        row = dict(zip(AXES, key, strict=True))
        row["switch_fig4"] = float(r4["switch_time"])
        row["switch_fig6"] = float(r6["switch_time"])
        row["max_Ebar_fig6"] = float(r6["max_Ebar"])
        miss = [abs(row[f"switch_{f}"] - t) for f, t in RIG.items()]
        row["miss"] = max(miss) if all(math.isfinite(m) for m in miss) else math.inf
        row["match_fig4"] = bool(miss[0] <= TOL)
        row["match_fig6"] = bool(miss[1] <= TOL)
        rows.append(row)
    return rows


BAND_SLOPE = 3000.0
"""N of rail friction per N m of hinge friction along the 12.6-s band (3 N per mN m, read off the
friction family's matches at kv 650; ``match`` prints the band's range in this variable)."""


BAND_RANGE = (4.75, 5.5)
"""The band's core, in N of ``rail + BAND_SLOPE x hinge``."""


def closeness(r: Mapping[str, Any]) -> tuple[int, float]:
    """Sort key of 'closest to both observations': observations without a switch, then the largest
    miss among those with one."""
    miss = [abs(r[f"switch_{f}"] - t) for f, t in RIG.items()]
    finite = [m for m in miss if math.isfinite(m)]
    return len(miss) - len(finite), max(finite) if finite else math.inf


def part_match(out: Path, quick: bool, docs: bool) -> dict[str, list[dict[str, Any]]]:
    """Print, per family, how many plants reproduce each observation and both, and the closest."""
    found = {}
    for family in FAMILIES:
        rows = paired(family, out, quick)
        found[family] = rows
        varied = [k for k in AXES if len({r[k] for r in rows}) > 1]
        n = len(rows)
        m4 = sum(r["match_fig4"] for r in rows)
        m6 = sum(r["match_fig6"] for r in rows)
        both = [r for r in rows if r["match_fig4"] and r["match_fig6"]]
        sw6 = np.array([r["switch_fig6"] for r in rows])
        sw4 = np.array([r["switch_fig4"] for r in rows])
        print(f"== match {family}: {n} plants over {', '.join(varied)}")
        print(f"  Ebar* = 1.44 switches in {np.isfinite(sw4).sum()}/{n} (within 15 s), within "
              f"{RIG['fig4']} +- {TOL} s: {m4}/{n}; median switch "
              f"{_fmt(float(np.nanmedian(sw4)) if np.isfinite(sw4).any() else math.nan)} s")
        print(f"  Ebar* = 2.54 switches in {np.isfinite(sw6).sum()}/{n} (within 8 s), within "
              f"{RIG['fig6']} +- {TOL} s: {m6}/{n}; earliest switch "
              f"{_fmt(float(np.nanmin(sw6)) if np.isfinite(sw6).any() else math.nan)} s")
        print(f"  both: {len(both)}/{n}")
        best = sorted(rows, key=closeness)[:5]
        for r in best:
            print("   closest: " + " ".join(f"{k}={_fmt(r[k])}" for k in varied)
                  + f"  switch 1.44: {_fmt(r['switch_fig4'])} s  2.54: {_fmt(r['switch_fig6'])} s"
                  + f"  miss {_fmt(r['miss'])} s")
        if family == "friction":  # the 12.6-s band: rail + BAND_SLOPE x hinge over the matches, per kv
            for kv in sorted({r["kv"] for r in rows}):
                sub = [r for r in rows if r["kv"] == kv]
                hit = [r["rail_friction"] + BAND_SLOPE * r["hinge_friction"] for r in sub if r["match_fig4"]]
                inband = [r for r in sub if BAND_RANGE[0] - 1e-9 <= r["rail_friction"]
                          + BAND_SLOPE * r["hinge_friction"] <= BAND_RANGE[1] + 1e-9]
                near = sorted((abs(r["switch_fig4"] - RIG["fig4"]), r["switch_fig4"]) for r in sub
                              if math.isfinite(r["switch_fig4"]))[:5]
                print(f"  kv {kv:g}: Ebar* = 1.44 within {RIG['fig4']} +- {TOL} s at {len(hit)}/{len(sub)} "
                      f"(rail, hinge) points"
                      + (f"; rail + {BAND_SLOPE:g} N/(N m) x hinge over them {min(hit):g}-{max(hit):g} N"
                         if hit else "")
                      + (f", {sum(BAND_RANGE[0] <= h <= BAND_RANGE[1] for h in hit)} of them in "
                         f"{BAND_RANGE[0]:g}-{BAND_RANGE[1]:g} N, where "
                         f"{sum(r['match_fig4'] for r in inband)}/{len(inband)} grid points match"
                         if hit else "")
                      + "; closest switches " + ", ".join(f"{t:.3f}" for _, t in near) + " s")
        if "theta_dot0" in varied:  # the two rig runs need not have started from the same nudge
            plants: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
            for r in rows:
                plants.setdefault(tuple(r[k] for k in varied if k != "theta_dot0"), []).append(r)
            either = [(p, [r["theta_dot0"] for r in rs if r["match_fig4"]],
                       [r["theta_dot0"] for r in rs if r["match_fig6"]]) for p, rs in plants.items()]
            ok = [(p, a, b) for p, a, b in either if a and b]
            print(f"  plants reproducing both, each from its own nudge: {len(ok)}/{len(plants)}")
            for p, a, b in ok:
                print(f"   plant {p}: Ebar* = 1.44 from theta_dot(0) in {a}, 2.54 from {b}")
        if docs:
            write_csv(RESULTS / f"rig_match_{family}.csv", rows,
                      [*varied, "switch_fig4", "switch_fig6", "match_fig4", "match_fig6", "miss"])
    return found


def first_top(tr: Any) -> dict[str, Any]:
    """First time the pendulum comes within the entry gate |theta| <= 5 deg, and its rate there."""
    th = np.abs(np.asarray(tr["theta_wrapped"]))
    i = np.flatnonzero(th <= math.radians(5.0))
    if not i.size:
        return {"t_top": math.nan, "rate_top": math.nan}
    return {"t_top": float(tr["t"][i[0]]), "rate_top": float(abs(tr["theta_dot"][i[0]]))}


def part_arrival(out: Path, quick: bool) -> list[dict[str, Any]]:
    """Why Ebar* = 2.54 cannot switch at 4.6 s from the thesis start: the first arrival at the top.

    The selector can only enter at a top arrival; dry friction, a softer loop or a delay only slow
    the swing-up down, so the earliest arrival over the plants bounds the earliest possible switch.
    """
    grid = {"kv": [325.0, 650.0, 1300.0, 2600.0], "hinge_friction": [0.0, 0.001], "rail_friction": [0.0, 2.0]}
    if quick:
        grid = {"kv": [325.0, 650.0], "hinge_friction": [0.0], "rail_friction": [0.0]}
    rows = []
    for fig, nudge in (("fig6", math.pi / 180.0), ("fig6", 0.2)):
        spec = spec_of("rig_arrival", {**FIG_BASE[fig], "mode": "swingup", "theta_dot0": nudge}, grid, 16)
        rows += [{**r, "theta_dot0": nudge} for r in rows_with(spec, first_top)]
        snf = spec_of("rig_arrival_snf", {**FIG_BASE[fig], "mode": "swingup", "theta_dot0": nudge,
                                          "plant": "snf"}, {"kv": [325.0]}, 16)
        rows += [{**r, "theta_dot0": nudge, "kv": math.nan} for r in rows_with(snf, first_top)]
    for nudge in sorted({r["theta_dot0"] for r in rows}):
        sel = [r for r in rows if r["theta_dot0"] == nudge]
        print(f"== arrival: Ebar* = 2.54, swing-up only, theta_dot(0) = {nudge:.4f} rad/s: "
              "first |theta| <= 5 deg")
        for r in sel:
            where = ("ideal SNF" if r["plant"] == "snf" else
                     f"kv {r['kv']:g}, hinge {r['hinge_friction']:g} N m, rail {r['rail_friction']:g} N")
            print(f"   {where:42s} t = {_fmt(r['t_top'])} s, |theta_dot| = {_fmt(r['rate_top'])} rad/s")
        mj = [r["t_top"] for r in sel if r["plant"] == "mujoco" and math.isfinite(r["t_top"])]
        print(f"   earliest MuJoCo arrival {_fmt(min(mj) if mj else math.nan)} s (the rig switched at "
              f"{RIG['fig6']} s)")
    return rows


SEARCH_NUDGES = (math.pi / 180.0, 0.03, 0.05, 0.1, 0.2)


def part_search(out: Path, quick: bool, docs: bool) -> list[dict[str, Any]]:
    """Two-stage search for one plant reproducing both observations (``rig_search_fig6.toml``).

    Stage A: random plants and nudges on the Ebar* = 2.54 configuration. Stage B: every plant that
    switches within 4.6 +- 0.5 s there, on the Ebar* = 1.44 configuration from :data:`SEARCH_NUDGES`
    (the two rig runs need not have started from the same nudge).
    """
    spec = load_spec(SPECS / "rig_search_fig6.toml")
    if quick:
        spec = spec_of("rig_search_fig6_quick", spec.base, {"kv": [650.0]}, 16)
    rows6 = sweep_rows(spec, out)
    hits = [r for r in rows6 if abs(r["switch_time"] - RIG["fig6"]) <= TOL]
    sw = np.array([r["switch_time"] for r in rows6])
    print(f"== search stage A: {len(rows6)} random plants + nudges at Ebar* = 2.54: switch within 8 s in "
          f"{np.isfinite(sw).sum()}, within {RIG['fig6']} +- {TOL} s in {len(hits)}")
    keys = ("kv", "rail_friction", "hinge_friction")
    found = []
    for i, h in enumerate(hits):
        base = {**FIG_BASE["fig4"], **{k: h[k] for k in keys}}
        nudges = [float(v) for v in (SEARCH_NUDGES[:2] if quick else SEARCH_NUDGES)]
        rows4 = sweep_rows(spec_of(f"rig_search_fig4_{i:03d}", base, {"theta_dot0": nudges}, 16), out)
        t4 = {r["theta_dot0"]: r["switch_time"] for r in rows4}
        ok = [n for n, t in t4.items() if abs(t - RIG["fig4"]) <= TOL]
        row = {**{k: h[k] for k in keys}, "nudge_fig6": h["theta_dot0"], "switch_fig6": h["switch_time"],
               **{f"switch_fig4_{n:.4f}": t for n, t in t4.items()}, "both": bool(ok)}
        found.append(row)
        print(f"   kv {h['kv']:.0f}, rail {h['rail_friction']:.3f} N, hinge "
              f"{h['hinge_friction'] * 1e3:.3f} mN m: "
              f"2.54 from {h['theta_dot0']:.3f} rad/s switches at {h['switch_time']:.3f} s; 1.44 switches at "
              + ", ".join(f"{_fmt(t)} s ({n:.4f})" for n, t in t4.items())
              + ("  <- both" if ok else ""))
    print(f"   plants reproducing both: {sum(r['both'] for r in found)}/{len(found)}")
    if hits:  # the rig ran Fig. 6.11-6.12 with both schemes: the implicit one on the same hits
        base = {**FIG_BASE["fig6"], "scheme": "implicit"}
        imp = []
        for h in hits:
            fixed = {**base, **{k: h[k] for k in keys if k != "kv"}, "theta_dot0": h["theta_dot0"]}
            spec_i = spec_of(f"rig_search_fig6_implicit_{len(imp):03d}", fixed, {"kv": [h["kv"]]}, 16)
            imp += [(h["switch_time"], r["switch_time"]) for r in sweep_rows(spec_i, out)]
        print("   implicit scheme (6.15) on the same hits, switch explicit / implicit [s]: "
              + ", ".join(f"{a:.3f} / {_fmt(b)}" for a, b in imp))
    if docs and found:
        write_csv(RESULTS / "rig_search.csv", found, list(found[0]))
    return found


BAND = ((3.75, 0.0005), (3.0, 0.00075), (2.0, 0.001), (1.5, 0.00125), (0.75, 0.0015), (0.0, 0.00175))
"""(rail N, hinge N m) points along the 12.6-s band of the friction family at kv = 650."""


def _span(values: list[float]) -> str:
    return f"{min(values):g}-{max(values):g}" if values else "-"


def part_band(out: Path, quick: bool, docs: bool) -> list[dict[str, Any]]:
    """The search the other way round: plants on the 12.6-s band (Ebar* = 1.44 from the thesis start)
    at Ebar* = 2.54 from a fine grid of nudges theta_dot(0) = 0.02-0.30 rad/s in steps of 5 mrad/s;
    every nudge that reproduces 4.6 s is then tried at Ebar* = 1.44 too (one start for both runs)."""
    nudges = [round(float(v), 4) for v in np.arange(0.02, 0.3001, 0.005)]
    band = BAND[:1] if quick else BAND
    if quick:
        nudges = nudges[::14]
    rows = []
    for rail, hinge in band:
        base = {**FIG_BASE["fig6"], "kv": 650.0, "rail_friction": rail, "hinge_friction": hinge}
        name = f"rig_band_fig6_{rail:g}_{hinge * 1e3:g}" + ("_quick" if quick else "")
        got = sweep_rows(spec_of(name, base, {"theta_dot0": nudges}, 64), out)
        sw = {r["theta_dot0"]: r["switch_time"] for r in got}
        ok = [n for n, t in sw.items() if abs(t - RIG["fig6"]) <= TOL]
        fin = {n: t for n, t in sw.items() if math.isfinite(t)}
        same: dict[float, float] = {}
        fine6: dict[float, float] = {}
        window = ""
        if ok:
            # the nudge window at 0.5 mrad/s steps around the hits, at both configurations (the same
            # plant and the same nudge at Ebar* = 1.44: one start for both rig runs)
            fine = sorted({round(n + d, 4) for n in ok for d in np.arange(-0.005, 0.00501, 0.0005)})
            if quick:
                fine = ok
            got6 = sweep_rows(spec_of(name + "_fine", base, {"theta_dot0": fine}, 64), out)
            fine6 = {r["theta_dot0"]: r["switch_time"] for r in got6}
            base4 = {**FIG_BASE["fig4"], "kv": 650.0, "rail_friction": rail, "hinge_friction": hinge}
            spec4 = spec_of(name.replace("fig6", "fig4") + "_fine", base4, {"theta_dot0": fine}, 64)
            got4 = sweep_rows(spec4, out)
            same = {r["theta_dot0"]: r["switch_time"] for r in got4}
            in6 = [n for n in fine if abs(fine6[n] - RIG["fig6"]) <= TOL]
            in4 = [n for n in fine if abs(same[n] - RIG["fig4"]) <= TOL]
            both = [n for n in in6 if n in in4]
            window = (f"   nudges {fine[0]:g}-{fine[-1]:g} rad/s in 0.5 mrad/s steps: Ebar* = 2.54 within "
                      f"{RIG['fig6']} +- {TOL} s from {len(in6)}/{len(fine)} ({_span(in6)}), Ebar* = 1.44 "
                      f"within {RIG['fig4']} +- {TOL} s from {len(in4)}/{len(fine)} ({_span(in4)}); both "
                      "from one "
                      f"start: {len(both)} ({_span(both)})")
            rows += [{"kv": 650.0, "rail_friction": rail, "hinge_friction": hinge, "theta_dot0": n,
                      "switch_fig6": fine6[n], "switch_fig4_same_nudge": same[n]} for n in fine
                     if n not in sw]
        rows += [{"kv": 650.0, "rail_friction": rail, "hinge_friction": hinge, "theta_dot0": n,
                  "switch_fig6": t, "switch_fig4_same_nudge": same.get(n, math.nan)} for n, t in sw.items()]
        print(f"== band: kv 650, rail {rail:g} N, hinge {hinge * 1e3:g} mN m (12.6-s band), Ebar* = 2.54 "
              f"over {len(nudges)} nudges {nudges[0]:g}-{nudges[-1]:g} rad/s: switches within 8 s from "
              f"{len(fin)}, "
              f"within {RIG['fig6']} +- {TOL} s from {len(ok)}"
              + (f" ({', '.join(f'{n:g}' for n in ok)})" if ok else "")
              + (f"; earliest {min(fin.values()):.3f} s" if fin else ""))
        if window:
            print(window)
    if docs:
        write_csv(RESULTS / "rig_band.csv", rows, ["kv", "rail_friction", "hinge_friction", "theta_dot0",
                                                  "switch_fig6", "switch_fig4_same_nudge"])
    return rows


# ------------------------------------------------------------------------------------------- sens
FIG_BASE = {
    "fig4": {"duration": 15.0, "scheme": "explicit", "mode": "full", "Ebar_star": 1.44, "x_ref": "0"},
    "fig6": {"duration": 8.0, "scheme": "explicit", "mode": "full", "Ebar_star": 2.54,
             "x_ref": "0:0,10:0.5,15:-0.5,20:0"},
}
SENS_POINTS = {"fig4": {"kv": 650.0, "rail_friction": 2.0, "hinge_friction": 0.001},
               "fig6": {"kv": 1145.4908503518845, "rail_friction": 4.156184565266029,
                        "hinge_friction": 0.0018738940848088404, "theta_dot0": 0.08813646029725601}}
"""The scan centres: a plant of the friction family that reproduces the Ebar* = 1.44 observation, and
the stage-A hit of ``search`` closest to reproducing both (docs/results/rig_search.csv)."""
SCAN = {"hinge_friction": ("abs", 0.0, 0.002), "rail_friction": ("abs", 0.0, 4.0), "kv": ("rel", 0.5, 1.5),
        "theta_dot0": ("rel", 0.5, 1.5)}
"""Scan range per key: absolute bounds, or relative to the point's value (then ``_rel`` in the name)."""


def scan(fig: str, point: Mapping[str, Any], key: str, values: list[float], out: Path
         ) -> list[dict[str, Any]]:
    """Switch time of ``fig``'s configuration at ``point`` with ``key`` over ``values``."""
    base = {**FIG_BASE[fig], **{k: v for k, v in point.items() if k != key}}
    name = (f"rig_scan_{fig}_{key}" + ("_rel" if SCAN[key][0] == "rel" else "")
            + ("" if len(values) >= 21 else "_quick"))  # a CI-size scan never meets a full one's store
    spec = spec_of(name, base, {key: values}, batch_size=max(len(values), 16))
    return sweep_rows(spec, out)




def part_sens(out: Path, quick: bool, points: Mapping[str, Mapping[str, Any]] | None = None
              ) -> dict[str, dict[str, Any]]:
    """1-D scans of the switch time through a point (per figure and parameter): the slope on the
    continuous branch through the point, the interval where it stays within +-TOL of the rig's time,
    and where the switch jumps to another top pass (or does not happen)."""
    n = 5 if quick else 21
    points = points or SENS_POINTS
    res: dict[str, dict[str, Any]] = {}
    for fig, point in points.items():
        for key, (kind, lo, hi) in SCAN.items():
            if key not in point:
                continue
            if kind == "rel":
                lo, hi = lo * point[key], hi * point[key]
            x0 = float(point[key])
            values = sorted([float(v) for v in np.linspace(lo, hi, n)
                             if abs(v - x0) > 1e-9 * max(1.0, abs(x0))] + [x0])
            rows = scan(fig, point, key, values, out)
            x = np.array([r[key] for r in rows])
            t = np.array([r["switch_time"] for r in rows])
            order = np.argsort(x)
            x, t = x[order], t[order]
            inside = np.abs(t - RIG[fig]) <= TOL
            x0 = float(point[key])
            br = [b for b in _branches(x, t) if b[0] <= x0 <= b[1]]
            slope = br[0][2] if br else math.nan
            span = (br[0][0], br[0][1]) if br else (math.nan, math.nan)
            res[f"{fig}:{key}"] = {"x": x, "t": t, "slope": slope, "branch": span,
                                   "inside": x[inside]}
            print(f"== sens {fig} ({', '.join(f'{k}={_fmt(v)}' for k, v in point.items())}) along {key}: "
                  f"branch through the point {_fmt(span[0])}..{_fmt(span[1])}, slope dt/d{key} = "
                  f"{_fmt(slope)} s per unit; within {RIG[fig]} +- {TOL} s at {inside.sum()}/{x.size} values"
                  + (f" ({_fmt(float(x[inside].min()))}..{_fmt(float(x[inside].max()))})" if inside.any()
                     else ""))
            print("   " + " ".join(f"{_fmt(a)}:{_fmt(b)}" for a, b in zip(x, t, strict=True)))
    return res


# ------------------------------------------------------------------------------------------- cert


CERT_CASES = ((0.0, 0.0), (0.0005, 0.0), (0.001, 0.0), (0.0015, 0.0), (0.0, 1.0), (0.0, 2.0), (0.001, 1.0))


def part_cert(out: Path, quick: bool) -> list[dict[str, Any]]:
    """The dU/dt decomposition along swing-up-only runs (20 s from the thesis start)."""
    from cartpole_mj.compose.simulate import RunConfig, simulate

    gains = SwingUpGains(Ebar_star=1.44)
    cases = CERT_CASES[:2] if quick else CERT_CASES
    dur = 4.0 if quick else 20.0
    rows = []
    print(f"== cert: swing-up only (4.12)+(4.15), Ebar* = 1.44, {dur:g} s from the thesis start; "
          "dU/dt per control period [J^2/kg^2/s]")
    print("   rail N | hinge N m | dU/dt>0 | max dU/dt | dry>0 | max dry | |dry|>|visc| | "
          "int damping | int viscous | int dry | int loop | residual rms / rms dU/dt")
    for hf, rf in cases:
        plant = PlantParams(hinge_friction=hf, rail_friction=rf)
        tr = simulate(RunConfig(mode="swingup", plant_params=plant, duration=dur, swingup=gains)).trajectory
        du, terms = cert_terms(tr, plant, gains)
        ts = float(tr["t"][1] - tr["t"][0])
        resid = du - sum(terms.values())
        dry = terms["dry hinge"]
        row = {"rail_friction": rf, "hinge_friction": hf,
               "frac_dU_pos": float(np.mean(du > 1e-9 * np.maximum(1.0, np.abs(np.asarray(tr["U"][:-1]))))),
               "max_dU": float(du.max()), "frac_dry_pos": float(np.mean(dry > 0)),
               "max_dry": float(dry.max()),
               "frac_dry_dominant": float(np.mean(np.abs(dry) > np.abs(terms["viscous"]))),
               **{f"int_{k.replace(' ', '_')}": float(v.sum() * ts) for k, v in terms.items()},
               "resid_rel": float(np.sqrt(np.mean(resid ** 2)) / np.sqrt(np.mean(du ** 2)))}
        rows.append(row)
        print(f"   {rf:6g} | {hf:9g} | {row['frac_dU_pos']:7.1%} | {row['max_dU']:9.3f} | "
              f"{row['frac_dry_pos']:5.1%} | {row['max_dry']:7.4f} | {row['frac_dry_dominant']:12.1%} | "
              f"{row['int_damping']:11.2f} | {row['int_viscous']:11.2f} | {row['int_dry_hinge']:7.3f} | "
              f"{row['int_inner_loop']:8.3f} | {row['resid_rel']:.4f}")
    return rows


# ------------------------------------------------------------------------------------------ stuck


def stuck_rows(omega0: float, hinge: list[float], rail: list[float], duration: float, out: Path,
               robust: bool = False) -> list[dict[str, Any]]:
    """Full scheme from ``theta = pi, theta_dot = omega0``: does the pendulum leave the bottom?"""
    spec = spec_of("rig_stuck", {"duration": duration, "theta_dot0": omega0, "Ebar_star": 1.44,
                                 "robust": robust},
                   {"hinge_friction": hinge, "rail_friction": rail},
                   batch_size=max(16, len(hinge) * len(rail)))

    def measure(tr: Any) -> dict[str, Any]:
        return {"max_dev": float(np.max(np.abs(np.asarray(tr["theta"]) - math.pi)))}

    return rows_with(spec, measure)


STUCK_DEV = 0.1
"""A run is stuck if theta stays within 0.1 rad of the bottom over the whole run."""


def part_stuck(out: Path, quick: bool) -> dict[str, Any]:
    """Breakaway threshold of the hinge friction for two nudges (MuJoCo) vs the linear estimate."""
    plant, gains = PlantParams(), SwingUpGains(Ebar_star=1.44)
    res: dict[str, Any] = {}
    for omega0 in (math.pi / 180.0, 0.05):
        est = linear_breakaway(plant, gains, omega0)
        grid = [float(v) for v in np.linspace(0.5 * est, 2.0 * est, 4 if quick else 31)]
        rows = stuck_rows(omega0, grid, [0.0], 4.0 if quick else 10.0, out)
        stuck = sorted((r["hinge_friction"], r["max_dev"] < STUCK_DEV) for r in rows)
        free = [h for h, s in stuck if not s]
        held = [h for h, s in stuck if s]
        lo = max(free) if free else math.nan
        hi = min(held) if held else math.nan
        monotone = not free or not held or max(free) < min(held)
        res[f"{omega0:.5f}"] = (lo, hi, est)
        print(f"== stuck: thesis scheme, theta_dot(0) = {omega0:.5f} rad/s, rail 0: leaves the bottom up to "
              f"hinge {_fmt(lo)} N m, stuck from {_fmt(hi)} N m (monotone: {monotone}); pendulum-only "
              f"estimate m_p l^1.5 omega0 sqrt(c - g) = {est:.5f} N m; ratio measured/estimate "
              f"{_fmt(0.5 * (lo + hi) / est)}")
    # rail friction alone also holds the bottom: the P loop's dead band |v_bar| < F_r / kv
    rail = [0.0, 0.5, 1.0, 2.0, 3.0, 4.0] if not quick else [0.0, 4.0]
    rows = stuck_rows(math.pi / 180.0, [0.0], rail, 4.0 if quick else 10.0, out)
    print("   rail friction alone (hinge 0, pi/180 rad/s): "
          + ", ".join(f"{r['rail_friction']:g} N {'stuck' if r['max_dev'] < STUCK_DEV else 'leaves'}"
                      for r in sorted(rows, key=lambda r: r["rail_friction"])))
    return res


# ----------------------------------------------------------------------------------------- cycles






def part_cycles(out: Path, quick: bool, docs: bool) -> list[dict[str, Any]]:
    """Oscillation after the transient per stabiliser and friction, and the describing function."""
    spec = load_spec(SPECS / "rig_cycles.toml")
    if quick:
        spec = spec.shrink(per_axis=2, duration=8.0)
    t0 = 4.0 if quick else 15.0

    def measure(tr: Any) -> dict[str, Any]:
        return oscillation(tr, t0)

    rows = rows_with(spec, measure)
    plant = PlantParams()
    df = {w: describing_function(plant, w) for w in ("rail", "hinge")}
    for w, d in df.items():
        print(f"== cycles: describing function, {w} friction: period {_fmt(d['period'])} s, theta amplitude "
              f"{_fmt(d['theta_per_unit'])} rad and x_c amplitude {_fmt(d['x_c_per_unit'])} m per unit "
              "friction "
              f"({'N' if w == 'rail' else 'N m'})")
    print(f"   measured after t = {t0:g} s (mode stabilizer, theta(0) = 0.05 rad):")
    print("   stabiliser | rail N | hinge N m | sustained | theta amp rad | x_c amp m | period s | "
          "DF theta amp | DF x_c amp | DF period")
    for r in sorted(rows, key=lambda r: (r["stabilizer"], r["rail_friction"], r["hinge_friction"])):
        only = ("rail" if r["rail_friction"] and not r["hinge_friction"]
                else "hinge" if r["hinge_friction"] and not r["rail_friction"] else "")
        f = r["rail_friction"] if only == "rail" else r["hinge_friction"]
        d = df.get(only, {"theta_per_unit": math.nan, "x_c_per_unit": math.nan, "period": math.nan})
        r["df_theta_amp"] = d["theta_per_unit"] * f if only else math.nan
        r["df_x_c_amp"] = d["x_c_per_unit"] * f if only else math.nan
        r["df_period"] = d["period"] if only else math.nan
        if "theta_amp" not in r:  # the run failed (its row has the error)
            r.update(theta_amp=math.nan, x_c_amp=math.nan, period=math.nan, sustained=False)
        print(f"   {r['stabilizer']:10s} | {r['rail_friction']:6g} | {r['hinge_friction']:9g} | "
              f"{r['sustained']!s:9s} | {_fmt(r['theta_amp']):13s} | {_fmt(r['x_c_amp']):9s} | "
              f"{_fmt(r['period']):8s} | {_fmt(r['df_theta_amp']):12s} | {_fmt(r['df_x_c_amp']):10s} | "
              f"{_fmt(r['df_period'])}" + (f"  error: {r['error'][:60]}" if r.get("error") else ""))
    for which, key in (("rail", "rail_friction"), ("hinge", "hinge_friction")):
        other = "hinge_friction" if key == "rail_friction" else "rail_friction"
        sel = [r for r in rows if r[key] > 0 and r[other] == 0 and r["sustained"]]
        if not sel:
            continue
        per = {m: np.array([r[m] / r[key] for r in sel]) for m in ("theta_amp", "x_c_amp")}
        per_p = np.array([r["period"] for r in sel])
        d = df[which]
        th, xc = per["theta_amp"].mean(), per["x_c_amp"].mean()
        print(f"   {which} friction alone ({len(sel)} runs, all stabilisers): theta {th:.4g} (spread "
              f"{np.ptp(per['theta_amp']) / th:.1%}), x_c {xc:.4g} per unit friction, period "
              f"{per_p.mean():.4g} s; measured / DF: theta {th / d['theta_per_unit']:.3f}, x_c "
              f"{xc / d['x_c_per_unit']:.3f}, period {per_p.mean() / d['period']:.3f}")
    if docs:
        write_csv(RESULTS / "rig_cycles.csv", rows,
                  ["stabilizer", "rail_friction", "hinge_friction", "sustained", "theta_amp", "x_c_amp",
                   "period", "df_theta_amp", "df_x_c_amp", "df_period", "success", "error"])
    return rows


# ----------------------------------------------------------------------------------------- sweeps
def part_sweeps(out: Path, quick: bool, docs: bool) -> dict[str, list[dict[str, Any]]]:
    """The thesis scheme and the robust preset over rail x hinge dry friction (P and PI loop)."""
    res = {}
    for name in ("rig_success", "rig_success_pi"):
        spec = load_spec(SPECS / f"{name}.toml")
        rows = sweep_rows(spec, out, quick)
        res[name] = rows
        print(f"== sweeps {name}: success (stabilised at the end of 25 s) over rail x hinge dry friction")
        hinge = sorted({r["hinge_friction"] for r in rows})
        for robust in (False, True):
            print(f"   {'robust preset' if robust else 'thesis scheme'}: rows rail N, columns hinge N m "
                  + " ".join(f"{h:g}" for h in hinge))
            for rail in sorted({r["rail_friction"] for r in rows}):
                cells = []
                for h in hinge:
                    (r,) = [r for r in rows if r["robust"] == robust and r["rail_friction"] == rail
                            and r["hinge_friction"] == h]
                    cells.append(("ok " + _fmt(round(r["switch_time"], 2))) if r["success"] else
                                 ("stuck" if r["max_Ebar"] < -9.4 else "no"))
                print(f"     {rail:4g} | " + " | ".join(f"{c:9s}" for c in cells))
            n_ok = sum(r["success"] for r in rows if r["robust"] == robust)
            print(f"     success {n_ok}/{sum(r['robust'] == robust for r in rows)}")
        if docs:
            summary_csv(load_columns(out / spec.name),
                        tuple(spec.grid), RESULTS / f"{name}.csv")
    return res


def main(argv: list[str] | None = None) -> int:
    """Command line of the findings."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("parts", nargs="*", help=f"any of {', '.join(PARTS)} (default: all)")
    p.add_argument("--out", type=Path, default=REPO / "sweeps")
    p.add_argument("--quick", action="store_true",
                   help="CI size (tiny grids, short runs; nothing into docs/)")
    args = p.parse_args(argv)
    for name in args.parts:
        if name not in PARTS:
            p.error(f"unknown part {name!r}; choose from {', '.join(PARTS)}")
    docs = not args.quick
    for name in args.parts or PARTS:
        if name == "match":
            part_match(args.out, args.quick, docs)
        elif name == "band":
            part_band(args.out, args.quick, docs)
        elif name == "search":
            part_search(args.out, args.quick, docs)
        elif name == "arrival":
            part_arrival(args.out, args.quick)
        elif name == "sens":
            part_sens(args.out, args.quick)
        elif name == "cert":
            part_cert(args.out, args.quick)
        elif name == "stuck":
            part_stuck(args.out, args.quick)
        elif name == "cycles":
            part_cycles(args.out, args.quick, docs)
        else:
            part_sweeps(args.out, args.quick, docs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
