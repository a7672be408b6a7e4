"""``cartpole-mj design``: K_LQR, closed-loop poles and the matched nonlinear gains."""

from __future__ import annotations

import argparse

from cartpole_mj.cli._args import finite_float, nonnegative_float, positive_float
from cartpole_mj.core import jsonsafe

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("design", help="LQR and matched PID-PBC / IDA-PBC gains",
                       description="LQR on the SNF linearisation (4.31) with Q = diag(1, 60, 1, 12), "
                       "R = 1, and the nonlinear stabilisers' gains by K_LIN = -K_LQR.")
    p.add_argument("--r1", type=nonnegative_float, default=0.0276, help="joint friction (default 0.0276)")
    p.add_argument("--l", type=positive_float, default=0.484, help="pendulum length [m]")
    p.add_argument("--g", type=positive_float, default=9.81, help="gravity [m/s^2]")
    p.add_argument("--target-energy", type=finite_float, default=1.44, help="Ebar* for the (4.11) check")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_design)


def _design(args: argparse.Namespace) -> int:
    from cartpole_mj.core.params import Physical, SwingUpGains
    from cartpole_mj.design.report import design_report

    rep = design_report(Physical(l=args.l, g=args.g, r1=args.r1),
                        swingup=SwingUpGains(Ebar_star=args.target_energy))
    if args.json:
        out = {k: v for k, v in rep.items()}
        out["lqr"] = {k: v for k, v in rep["lqr"].items() if k != "P"}
        print(jsonsafe.dumps(out))
        return 0
    ph = rep["physical"]
    print(f"nominal pendulum: l = {ph['l']} m, g = {ph['g']} m/s^2, r1 = {ph['r1']}")
    print(f"controllability det = {rep['controllability_det']:.4f} (-g^2/l^4)")
    print("K_LQR  = [" + ", ".join(f"{k:.4f}" for k in rep["lqr"]["K"]) + "]")
    print("poles  = " + ", ".join(f"{re:.4f}{im:+.4f}j" if im else f"{re:.4f}"
                                  for re, im in rep["lqr"]["poles"]))
    pid = rep["pid_pbc"]
    print("PID-PBC: " + "  ".join(f"{k} = {pid[k]:.4f}" for k in ("KP", "KI", "KD", "ke", "ka", "ku")))
    for key, val in rep.items():
        if key not in ("physical", "lqr", "pid_pbc", "controllability_det", "swingup"):
            print(f"{key}: " + "  ".join(f"{k} = {v:.4f}" if isinstance(v, float) else f"{k} = {v}"
                                         for k, v in val.items()))
    sw = rep["swingup"]
    tb = sw["thesis_sufficient_bound"]
    verdict = "also holds" if tb["holds"] else f"does not hold for KV = {tb['KV']:g}, and is not needed"
    print(f"swing-up (4.11): singularity-free, min D over every state = {sw['D_lower_bound']:.4f} > 0 "
          f"(the thesis's sufficient bound KV > {tb['rhs']:.4f} {verdict})")
    return 0
