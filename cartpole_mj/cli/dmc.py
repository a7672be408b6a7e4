"""``cartpole-mj dmc``: the thesis schemes scored on dm_control's own cart-pole (suite return)."""

from __future__ import annotations

import argparse

from cartpole_mj.cli._args import add_robust_option, add_swingup_option, bounded_float, bounded_int
from cartpole_mj.core import jsonsafe

__all__ = ["MAX_CANDIDATES", "MAX_REFINE", "MAX_SEEDS", "register"]

SEED_MAX = 2**32 - 1
"""Largest episode seed (numpy's legacy seeding, used by dm_control)."""
MAX_SEEDS = 10_000
"""Most episodes per scheme (10 000 x 1000 steps; about an hour per combination on one core)."""
MAX_CANDIDATES = 100_000
"""Most random swing-up design candidates."""
MAX_REFINE = 100_000
"""Most refinement steps of the design search."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "dmc", help="score the schemes on dm_control's cartpole (mean/spread of the suite return)",
        description="Runs every registered scheme/stabiliser on suite.load('cartpole', TASK) for seeds "
        "0..N-1 (1000 steps of 10 ms) through a feedback-linearising force adapter, with gains "
        "designed for the suite pole's equivalent length by the project's design code. Every "
        "swing-up law hands over through the basin selector (levels of the stabiliser's basin "
        "estimate on the suite pole's SNF with the suite's limits; no hand-scaled gates).")
    p.add_argument("--task", choices=("swingup", "balance"), default="swingup", help="suite task")
    p.add_argument("--seeds", type=bounded_int(1, MAX_SEEDS), default=10,
                   help=f"number of seeded episodes, 1..{MAX_SEEDS} (default 10)")
    p.add_argument("--first-seed", type=bounded_int(0, SEED_MAX), default=0,
                   help="first seed, 0..2^32-1 with the last seed too (default 0)")
    p.add_argument("--scheme", default=None, help="only this scheme (default: every registered one)")
    p.add_argument("--stabilizer", default=None, help="only this stabiliser (default: every one)")
    p.add_argument("--candidates", type=bounded_int(0, MAX_CANDIDATES), default=120,
                   help=f"random swing-up design candidates of the thesis law, 0..{MAX_CANDIDATES} (0: "
                   "thesis Table 4.3 gains, Ebar* = 0; not used by other --swingup laws)")
    p.add_argument("--refine", type=bounded_int(0, MAX_REFINE), default=120,
                   help=f"evolution-strategy refinement steps of the design, 0..{MAX_REFINE} (default 120)")
    p.add_argument("--wide", action="store_true",
                   help="search the wider design space (with K_Delta; use with more --candidates/--refine)")
    p.add_argument("--acceleration-limit", type=bounded_float(1e-3, 500.0), default=None,
                   help="override the designed acceleration budget a_max [m/s^2] (study; the motor "
                   "then saturates)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_robust_option(p)
    add_swingup_option(p, extra=". On the suite the thesis law hands over through the basin selector too")
    p.set_defaults(func=_dmc)


def _combinations(args: argparse.Namespace) -> list[tuple[str, str]]:
    from cartpole_mj.cli import UsageError
    from cartpole_mj.compose.registry import SCHEMES, STABILIZERS
    from cartpole_mj.envs.score import scheme_combinations

    if args.scheme is not None and args.scheme not in SCHEMES:
        raise UsageError(f"scheme: unknown scheme {args.scheme!r}; choose from {', '.join(SCHEMES)}")
    if args.stabilizer is not None and args.stabilizer not in STABILIZERS:
        raise UsageError(f"stabilizer: unknown stabilizer {args.stabilizer!r}; choose from "
                         f"{', '.join(STABILIZERS)}")
    return [(sc, st) for sc, st in scheme_combinations()
            if (args.scheme is None or sc == args.scheme)
            and (args.stabilizer is None or st == args.stabilizer)]


def _dmc(args: argparse.Namespace) -> int:
    from cartpole_mj.cli import UsageError
    from cartpole_mj.envs.score import score
    from cartpole_mj.envs.suite_design import WIDE_SEARCH_SPACE, design_for_suite
    from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum

    last = args.first_seed + args.seeds - 1
    if last > SEED_MAX:
        raise UsageError(f"--first-seed: the last seed {last} (--first-seed + --seeds - 1) exceeds "
                         f"2^32-1 = {SEED_MAX}")
    combos = _combinations(args)
    env = load_suite(args.task, 0)
    pendulum = suite_pendulum(env.physics)
    env.close()
    thesis = args.swingup == "thesis"  # the search designs the thesis law's gains only
    stabs = tuple(dict.fromkeys(st for _, st in combos))
    design = design_for_suite(pendulum, candidates=args.candidates if thesis else 0,
                              refine=args.refine if thesis else 0,
                              acceleration_limit=args.acceleration_limit,
                              search_space=WIDE_SEARCH_SPACE if args.wide else None, stabilizers=stabs)
    rows = score(args.task, args.seeds, design, combos, first_seed=args.first_seed, robust=args.robust,
                 swingup_law=args.swingup)
    if args.json:
        # the suite adapter designs on the suite pole's own parameters: design source "plant"
        print(jsonsafe.dumps({"task": args.task, "seeds": args.seeds, "first_seed": args.first_seed,
                              "design_source": "plant", "design": design.as_dict(), "results": rows}))
        return 0
    d = design.as_dict()
    sw = d["swingup"]
    print(f"suite cartpole-{args.task}, seeds {args.first_seed}..{args.first_seed + args.seeds - 1}; "
          f"nominal l_eq = {d['nominal']['l_eq']:.4f} m, a_max = {d['limits']['acceleration']:.3f} m/s^2; "
          f"swing-up law {args.swingup}")
    if thesis:
        keys = ("kc", "kE", "KV", "kx", "ky", "Ebar_star")
        print("swing-up: " + "  ".join(f"{k} = {sw[k]:.4g}" for k in keys))
    for name, b in d["basin_selector"].items():
        print(f"basin selector ({name}): enter e'Pe <= {b['c_enter']:.3f}, leave > {b['c_exit']:.3f} "
              f"and |theta| >= {b['theta_exit_deg']:.1f} deg, never beyond {b['theta_max_deg']:.1f} deg")
    print(f"{'scheme':<10} {'stabilizer':<10} {'mean':>8} {'std':>7} {'min':>8} {'max':>8} "
          f"{'t_esc[s]':>8} {'t_up[s]':>8} {'t_sw[s]':>8} {'caught':>7} {'bound':>7} {'sat':>5}")
    for r in rows:
        s = r["return"]
        print(f"{r['scheme']:<10} {r['stabilizer']:<10} {s['mean']:8.1f} {s['std']:7.1f} {s['min']:8.1f} "
              f"{s['max']:8.1f} {r['t_escape']:8.2f} {r['t_upright']:8.2f} {r['t_switch']:8.2f} "
              f"{r['reached']:>3}/{r['seeds']:<3} {r['upright_bound']['mean']:7.1f} {r['saturated']:5.3f}")
    print("bound: return if the pole were held perfectly from its first arrival within 20 deg of upright; "
          "sat: fraction of steps at the motor's force limit")
    return 0
