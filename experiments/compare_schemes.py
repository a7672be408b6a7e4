"""Thesis section 6.5: the explicit and the implicit control schemes side by side on the MuJoCo plant.

Both full schemes (explicit: swing-up (4.12)+(4.15) with PID-PBC (4.20); implicit: swing-up (6.15)+(6.18)
with the algebraic IDA-PBC (6.21)) share the selector, the integrator, the LQR the stabilisers are
matched to, and the plant. Experiments:

* ``fig6.12``: Ebar* = 2.54, x_c* = 0 / 0.5 / -0.5 / 0 m on [0,10) / [10,15) / [15,20) / [20,25] s;
* ``fig6.12-gate1``: the same with the selector's ``|theta_dot|`` entry gate widened from 0.4 to
  1.0 rad/s (not in the thesis; on this plant the first arrival at the top is at 0.98 rad/s);
* ``default``: Ebar* = 1.44, x_c* = 0, 30 s (Fig. 4.13-4.14 / 6.9-6.10);
* ``default+steps``: Ebar* = 1.44 with the Fig. 6.12 steps 5 s later (0 / 0.5 / -0.5 / 0 m on
  [0,15) / [15,20) / [20,25) / [25,30] s), so that every step happens after the switch (not in
  the thesis; added because on this plant ``fig6.12`` never switches, see docs/results/implicit.md);
* ``fig6.6``: stabiliser only from the upright, x_c* = 0.5 / -0.5 / 0 m on [0,5) / [5,10) / [10,15] s.

For each run it reports the first switch time, the number of drops back to swing-up, the tracking
error ``|x_c - x_c*|`` at the end of every reference segment that starts while stabilising
(i.e. just before the next step), the peak ``|theta|`` after the first such step, the peak velocity
command ``|v_bar|`` and the peak actuator force, and prints a Markdown table.

Usage::

    /work/venv/bin/python experiments/compare_schemes.py            # all experiments
    /work/venv/bin/python experiments/compare_schemes.py --only fig6.6 default
    /work/venv/bin/python experiments/compare_schemes.py --dae      # DAE (6.4) vs SNF validation
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.compose.simulate import THESIS_X0, RunConfig, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.core.reference import parse_schedule

__all__ = ["EXPERIMENTS", "SCHEMES", "Experiment", "compare", "dae_validation", "main", "markdown_table",
           "run_metrics_row"]

SCHEMES = {"explicit": ("explicit", "pid-pbc"), "implicit": ("implicit", "ida-pbc")}
"""Scheme label -> (swing-up scheme, stabiliser): Fig. 4.11 and Fig. 6.8."""


@dataclass(frozen=True)
class Experiment:
    """One experiment of the comparison."""

    name: str
    Ebar_star: float
    x_ref: str
    duration: float
    mode: str = "full"
    x0: ExplicitState = THESIS_X0
    theta_dot_enter: float | None = None
    """Selector entry gate on ``|theta_dot|`` [rad/s]; None = the thesis's 0.4."""


EXPERIMENTS = {
    "fig6.12": Experiment("fig6.12", 2.54, "0:0,10:0.5,15:-0.5,20:0", 25.0),
    "fig6.12-gate1": Experiment("fig6.12-gate1", 2.54, "0:0,10:0.5,15:-0.5,20:0", 25.0,
                                theta_dot_enter=1.0),
    "default": Experiment("default", 1.44, "0", 30.0),
    "default+steps": Experiment("default+steps", 1.44, "0:0,15:0.5,20:-0.5,25:0", 30.0),
    "fig6.6": Experiment("fig6.6", 1.44, "0:0.5,5:-0.5,10:0", 15.0, mode="stabilizer",
                         x0=ExplicitState(0.0, 0.0, 0.0, 0.0)),
}


def run_metrics_row(exp: Experiment, label: str, plant_params: PlantParams) -> dict[str, Any]:
    """Run one scheme on one experiment and collect the comparison metrics (and the trajectory)."""
    scheme, stabilizer = SCHEMES[label]
    selector = (SelectorThresholds() if exp.theta_dot_enter is None
                else SelectorThresholds(theta_dot_enter=exp.theta_dot_enter))
    cfg = RunConfig(scheme=scheme, stabilizer=stabilizer, mode=exp.mode, plant="mujoco", selector=selector,
                    plant_params=plant_params, swingup=SwingUpGains(Ebar_star=exp.Ebar_star),
                    x0=exp.x0, duration=exp.duration, x_ref=parse_schedule(exp.x_ref))
    res = simulate(cfg)
    tr = res.trajectory
    t, mode = tr["t"], tr["mode"]
    sched = cfg.x_ref
    bounds = [*sched.times, exp.duration]
    errors: list[float | None] = []
    peak_theta: list[float | None] = []
    stab = mode == MODE_STABILIZE
    for i, (t0, t1) in enumerate(itertools.pairwise(bounds)):
        k0 = min(int(np.searchsorted(t, t0)), len(t) - 1)
        k_end = len(t) - 1 if i == len(sched.times) - 1 else int(np.searchsorted(t, t1)) - 1
        # the stabiliser holds from the later of the segment start and its entry to the segment end
        entered = np.flatnonzero(stab[k0:k_end + 1])
        held = entered.size > 0 and bool(np.all(stab[k0 + entered[0]:k_end + 1]))
        errors.append(abs(float(tr["x_c"][k_end] - sched.values[i])) if held else None)
        if i >= 1:
            whole = bool(np.all(stab[k0:k_end + 1]))
            peak_theta.append(math.degrees(float(np.max(np.abs(tr["theta_wrapped"][k0:k_end + 1]))))
                              if whole else None)
    m = res.metrics

    def peak(column: str, phase: np.ndarray) -> float | None:
        a = tr[column][phase]
        a = a[np.isfinite(a)]
        return float(np.max(np.abs(a))) if a.size else None

    return {
        "experiment": exp.name,
        "scheme": label,
        "mode": exp.mode,
        "switch_time": m["switch_time"],
        "drops": m["n_switches_to_swingup"],
        "stabilized": m["stabilized"],
        "segment_errors": errors,
        "peak_theta_after_steps_deg": peak_theta,
        "peak_v_bar": (peak("v_bar", ~stab), peak("v_bar", stab)),
        "peak_force": (peak("force", ~stab), peak("force", stab)),
        "guard_events": m["events"]["denominator_guard"],
        "trajectory": tr,
    }


def _max_diff(a: dict, b: dict, k0: int, k1: int) -> float | None:
    """``max |a - b|`` of ``theta`` and ``x_c`` over rows ``[k0, k1)`` (None if empty)."""
    if k1 <= k0:
        return None
    return max(float(np.max(np.abs(a[c][k0:k1] - b[c][k0:k1]))) for c in ("theta", "x_c"))


def compare(names: list[str] | None = None, plant_params: PlantParams | None = None) -> list[dict[str, Any]]:
    """Both schemes on each named experiment (default: all), on the MuJoCo plant ``plant_params``."""
    plant_params = plant_params or PlantParams()
    rows = []
    for name in names or list(EXPERIMENTS):
        if name not in EXPERIMENTS:
            raise SystemExit(f"compare_schemes: error: --only: unknown experiment {name!r}; "
                             f"choose from {', '.join(EXPERIMENTS)}")
        pair = [run_metrics_row(EXPERIMENTS[name], label, plant_params) for label in SCHEMES]
        a, b = (p["trajectory"] for p in pair)
        n = min(len(a["t"]), len(b["t"]))
        sw = [p["switch_time"] for p in pair]
        if EXPERIMENTS[name].mode == "stabilizer":
            k_sw = 0  # the stabiliser runs from t = 0: everything is "after the switch"
        else:
            k_sw = n if None in sw else int(np.searchsorted(a["t"], min(sw)))
        before = _max_diff(a, b, 0, k_sw)
        after = _max_diff(a, b, k_sw, n)
        for p in pair:
            p["diff_before_switch"] = before
            p["diff_after_switch"] = after
        rows.extend(pair)
    return rows


def _f(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The side-by-side table (one line per experiment and scheme)."""
    head = ("| experiment | scheme | switch [s] | drops | abs(x_c - x_c*) at segment ends [mm] "
            "| peak abs(theta) after each step [deg] | peak abs(v_bar) swing-up / stabilise [m/s] "
            "| peak abs(F) swing-up / stabilise [N] | guard events "
            "| max abs diff to the other scheme before / after switch [rad or m] |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        if r["switch_time"] is None:
            switch = "stabiliser only" if r["mode"] == "stabilizer" else "never"
        else:
            switch = f"{r['switch_time']:.3f}"
        errs = " / ".join(_f(None if e is None else 1e3 * e, ".3g") for e in r["segment_errors"])
        peaks = " / ".join(_f(p, ".2f") for p in r["peak_theta_after_steps_deg"]) or "no step"
        vb = " / ".join(_f(p, ".3f") for p in r["peak_v_bar"])
        fo = " / ".join(_f(p, ".2f") for p in r["peak_force"])
        diff = f"{_f(r['diff_before_switch'], '.1e')} / {_f(r['diff_after_switch'], '.1e')}"
        lines.append(f"| {r['experiment']} | {r['scheme']} | {switch} | {r['drops']} | {errs} | {peaks} "
                     f"| {vb} | {fo} | {r['guard_events']} | {diff} |")
    return "\n".join(lines)


def dae_validation(duration: float = 10.0, substeps: int = 8) -> list[dict[str, Any]]:
    """The implicit DAE reference (6.4) against the explicit SNF, closed loop, same scheme and input.

    Returns, per run, the largest state difference over ``duration`` and the constraint residuals of
    the DAE (with projection: per-step residual before projection; without: accumulated drift).
    """
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.registry import DesignSpec, build_scheme
    from cartpole_mj.core.params import Physical
    from cartpole_mj.plant.dae import DAEPlant
    from cartpole_mj.plant.snf import SNFPlant
    from cartpole_mj.simulation.loop import run_loop

    ph = Physical()
    lim = CommandLimits(3.0, 30.0)
    runs = {"fig6.6 IDA-PBC": ("stabilizer", ExplicitState(0.0, 0.0, 0.0, 0.0), "0:0.5,5:-0.5,10:0"),
            "full implicit scheme": ("full", THESIS_X0, "0")}
    out = []
    for name, (mode, x0, ref) in runs.items():
        cols = {}
        drift = {}
        for key, plant in (("dae", DAEPlant(ph, 0.001, substeps, lim)),
                           ("dae-none", DAEPlant(ph, 0.001, substeps, lim, stabilization="none")),
                           ("snf", SNFPlant(ph, 0.001, substeps, lim))):
            scheme = build_scheme("implicit", None, SwingUpGains(Ebar_star=1.44), SelectorThresholds(),
                                  DesignSpec(ph), 0.001, lim, mode)
            cols[key] = run_loop(plant, scheme, x0, duration, parse_schedule(ref)).columns()
            if key.startswith("dae"):
                drift[key] = plant.drift
        diff = max(float(np.max(np.abs(cols["dae"][c] - cols["snf"][c])))
                   for c in ("theta", "x_c", "theta_dot", "x_c_dot"))
        out.append({"run": name, "max_state_diff": diff,
                    "phi_rel_projection": drift["dae"].phi_rel,
                    "radial_velocity_projection": drift["dae"].radial_velocity,
                    "phi_rel_none": drift["dae-none"].phi_rel,
                    "radial_velocity_none": drift["dae-none"].radial_velocity})
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and print the Markdown table (``--dae``: the DAE-vs-SNF validation)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="+", default=None, choices=list(EXPERIMENTS),
                   help="experiments to run (default: all)")
    p.add_argument("--dae", action="store_true",
                   help="instead: the implicit DAE reference vs the explicit SNF over 10 s, closed loop")
    args = p.parse_args(argv)
    if args.dae:
        print("| run (10 s, RK4 8 substeps/ms) | max abs state diff DAE vs SNF | max phi/l^2, projection "
              "| max b^T r_dot / l, projection [m/s] | max phi/l^2, none | max b^T r_dot / l, none [m/s] |")
        print("|" + "---|" * 6)
        for r in dae_validation():
            print(f"| {r['run']} | {r['max_state_diff']:.1e} | {r['phi_rel_projection']:.1e} | "
                  f"{r['radial_velocity_projection']:.1e} | {r['phi_rel_none']:.1e} | "
                  f"{r['radial_velocity_none']:.1e} |")
        return 0
    print(markdown_table(compare(args.only)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
