"""``cartpole-mj basin``: region of attraction of a stabiliser as a certified level set (issue 10)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cartpole_mj.cli._args import (
    MAX_SEED,
    add_design_option,
    add_plant_options,
    bounded_float,
    bounded_int,
    check_output_file,
    plant_params_from,
)
from cartpole_mj.core import jsonsafe
from cartpole_mj.schema.limits import MAX_DURATION

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("basin", help="estimate a stabiliser's region of attraction (certified level)",
                       description="Seeded stabiliser-only runs from samples in the full 4-D state "
                       "(with a reference offset); prints the largest level of V = e'Pe (LQR Riccati "
                       "P) or of Hd below which every sample converged, the certified level "
                       "(margin x level) and the exit level, and saves the estimate with the "
                       "empirical map (cartpole_mj/compose/basin.py).")
    p.add_argument("--stabilizer", default="lqr", help="lqr | pid-pbc | ida-pbc (default lqr)")
    p.add_argument("--plant", default="snf", choices=["snf", "mujoco"],
                   help="snf (the nominal ideal model, default) or mujoco (the plant options)")
    add_plant_options(p)
    add_design_option(p, "the stabiliser (its gains and P)")
    p.add_argument("--lyapunov", default="quadratic", choices=["quadratic", "storage"],
                   help="quadratic: e'Pe (default); storage: Hd - Hd(x*) of the PBC laws")
    p.add_argument("--samples", type=bounded_int(1, 100_000), default=256, help="samples (default 256)")
    p.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=0, help="seed (default 0)")
    p.add_argument("--duration", type=bounded_float(0.1, MAX_DURATION), default=8.0,
                   help="seconds per run (default 8)")
    p.add_argument("--delay-ms", type=bounded_float(0.0, 1000.0), default=0.0,
                   help="actuation delay [ms], a whole number of control periods (default 0)")
    p.add_argument("--margin", type=bounded_float(0.0, 1.0, True), default=0.8,
                   help="certified = margin x level, in (0, 1] (default 0.8)")
    p.add_argument("--c-max", type=bounded_float(0.0, 1e6, True), default=None,
                   help="largest sampled level of e'Pe (default: 4x the level touching theta_max)")
    p.add_argument("--ref-range", type=bounded_float(0.0, 20.0), default=0.3,
                   help="references x_c* uniform in [-R, R] m (default 0.3)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE.json",
                   help="save the estimate and the per-sample map")
    p.add_argument("--json", action="store_true", help="print one JSON object (without the map)")
    p.set_defaults(func=_basin)


def _basin(args: argparse.Namespace) -> int:
    from cartpole_mj.compose.basin import estimate_basin
    from cartpole_mj.compose.registry import STABILIZERS
    from cartpole_mj.compose.simulate import resolve_design_source
    from cartpole_mj.core.params import ParameterError, PlantParams

    if args.stabilizer not in STABILIZERS:
        raise ParameterError("stabilizer", f"unknown stabilizer {args.stabilizer!r}; choose from "
                             f"{', '.join(STABILIZERS)}")
    if not args.margin <= 1.0:
        raise ParameterError("margin", f"must be in (0, 1], got {args.margin!r}")
    params = plant_params_from(args)
    check_output_file(args.out, "--out", ".json")
    design = resolve_design_source(args.design, False)  # basin takes no nominal pendulum
    nominal = params.nominal() if design == "plant" else PlantParams().nominal()
    est = estimate_basin(args.stabilizer, args.plant, plant_params=params, nominal=nominal,
                         lyapunov=args.lyapunov,
                         samples=args.samples, seed=args.seed, duration=args.duration,
                         delay_ms=args.delay_ms, margin=args.margin, c_max=args.c_max,
                         ref_range=args.ref_range)
    if args.out is not None:
        from cartpole_mj.schema.files import write_text

        write_text(args.out, jsonsafe.dumps(est.to_dict()) + "\n")
    if args.json:
        print(jsonsafe.dumps({**est.summary(), "design": design}))
        return 0
    print(f"stabilizer={est.stabilizer} plant={est.plant} design={design} V={est.lyapunov} "
          f"samples={est.n_samples} seed={est.seed} delay={est.delay_ms:g} ms")
    print(f"  converged: {est.n_converged}/{est.n_samples} (sampled e'Pe up to {est.c_max:.4g})")
    print(f"  level = {est.level:.6g}   certified (x{est.margin:g}) = {est.certified:.6g}   "
          f"exit level (e'Pe) = {est.exit_level:.6g}   theta_max = {est.theta_max:.4f} rad")
    if est.sample_bound:
        print("  no sample with |theta| < theta_max failed: the level is the largest sampled one, a lower "
              "bound (raise --c-max)")
    return 0
