"""CPU time of ``identify`` with its defaults, per stage, and what it recovers (issue 22 item 2).

Recordings: ``excite --plateaus`` runs (20 s at 1 kHz) on the hidden plants of
``tests/sysid_hidden.py`` (variations of the independent MJCF: capsule rod + tip mass, dry and
viscous friction on both joints, a P velocity actuator, 2- and 4-ms command delay), positions only,
noisy and quantised; ``--long ROWS`` adds one recording of ``ROWS`` rows (a 1-kHz open-loop
multisine on the project's plant with hidden values, one ``mujoco.rollout`` call) to show that the
time is bounded whatever the length. The fit runs on one thread (``nthread=1``): the CPU time is
that of one core. Prints CPU seconds per stage (``Identification.timing``), the total
(``time.process_time``, every thread of this process), the relative error of every identifiable
combination and the held-out replay error (last 25 %, 1-s windows) of the identified and the default
plant.

``--pi NAMES`` adds the hidden PI drives of ``experiments/calibrate_hidden.py`` recorded as
``experiments/identify_pi.py`` does (``excite`` with the default plant's limits, 20 s at 1 kHz, noisy
positions; ``NAME_exact``: exact positions, where the PI fit leaves more than ``PI_TRY_RATIO`` x the
floor and the P structure is tried too), fitted as that script does (0.5-s windows, the default plant as
base). ``--earlier`` also runs each recording with the search before issue 22's speed-up (every
structure tried fitted on every window, no fit stopped early, PI windows stepped period by period:
``STRUCTURE_SCAN_RATIO = inf``, ``STOP_EARLY = FAST_PI_ROLLOUT = False``) and prints both, side by side.
Each line ends with the goal (<= 60 s of CPU) met or not.

    nice -n 10 python experiments/bench_identify.py                # plants A and B
    nice -n 10 python experiments/bench_identify.py --long 2000000 --plants ''
    nice -n 10 python experiments/bench_identify.py --plants '' --pi pi_loop,pi_loop_exact --earlier
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.combinations import relative_errors
from cartpole_mj.sysid.identify import identify, split_recording
from cartpole_mj.sysid.replay import replay


def long_recording(rows: int, seed: int = 0) -> tuple[dict, PlantParams]:
    """``rows`` rows at 1 kHz of a multisine velocity command on the project's plant with hidden
    values, positions only (noise and quantisation as the judged recordings)."""
    from cartpole_mj.core.coords import ExplicitState
    from cartpole_mj.simulation.rollout import fast_open_loop_rollout
    from tests.sysid_cases import positions_only

    truth = PlantParams(m_p=0.25, m_rod=0.06, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4,
                        kv=420.0, actuation_delay=0.003)
    rng = np.random.default_rng(seed)
    ts = 0.001
    t = np.arange(rows) * ts
    freqs = rng.uniform(0.2, 3.0, 8)
    amp = 0.25 / len(freqs)  # sum of the position amplitudes: 0.25 m
    v = sum(amp * 2 * np.pi * f * np.cos(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi)) for f in freqs)
    v = np.clip(v - v.mean(), -2.5, 2.5)
    one = np.ones(1)
    th, xc = fast_open_loop_rollout([truth], ts, ExplicitState(np.pi * one, 0 * one, 0.5 * one, v[:1]),
                                    v[None, :-1], np.repeat(v[:1], 3)[None, :], nthread=1)
    cols = {"t": t, "theta": np.concatenate([[np.pi], th[0]]), "x_c": np.concatenate([[0.0], xc[0]]),
            "v_bar": np.concatenate([v[:-1], [np.nan]])}
    full = {**cols, "theta_dot": np.full(rows, np.nan), "x_c_dot": np.full(rows, np.nan),
            "force": np.full(rows, np.nan)}
    return positions_only(full, seed), truth


PROGRESS = False
"""A progress bar on stderr (``--progress``)."""
GOAL_CPU = 60.0
"""Issue 22 item 2: a 20-s recording at 1 kHz identified in at most this many seconds of CPU."""


def pi_recording(name: str) -> tuple[dict, PlantParams]:
    """``experiments/identify_pi.py``'s recording of the hidden PI drive ``name`` (``NAME_exact``:
    exact positions)."""
    from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
    from cartpole_mj.sysid.excite import excite
    from experiments.calibrate_hidden import HIDDEN
    from tests.sysid_cases import positions_only

    h = HIDDEN[name.removesuffix("_exact")]
    r = excite(PlantParams(), 20.0, 0.001, nudge=1.0, seed=0, plant=MuJoCoPlant(h, 0.001), plateaus=True)
    cols = r.trajectory.columns if name.endswith("_exact") else positions_only(r.trajectory.columns, 3)
    return {k: np.asarray(cols[k]) for k in ("t", "theta", "x_c", "v_bar")}, h


def earlier_search(on: bool) -> None:
    """Switch ``identify`` to the search before issue 22's speed-up (``on``) or back."""
    from cartpole_mj.sysid import identify as ident

    ident.STRUCTURE_SCAN_RATIO = math.inf if on else 2.0
    ident.STOP_EARLY = ident.FAST_PI_ROLLOUT = not on


BEFORE_FLAGS = {"SINGLE_BLAS_THREAD": (False, True), "SATURATED_WINDOWS": (False, True)}
"""``identify``'s switches of issue 22's second speed-up and saturation handling: ``name -> (before,
now)`` (``--before`` runs each recording with the first values too)."""


def before_change(on: bool) -> None:
    """Switch ``identify`` to the code before the one-BLAS-thread and saturated-window change (``on``)
    or back."""
    from cartpole_mj.sysid import identify as ident

    for name, (old, new) in BEFORE_FLAGS.items():
        setattr(ident, name, old if on else new)


def run(name: str, rec: dict, truth: PlantParams, pi_protocol: bool = False, earlier: bool = False,
        before: bool = False) -> None:
    variants = ((("earlier search", True, True),) if earlier else ()) + \
        ((("before", False, True),) if before else ()) + (("now", False, False),)
    for label, old, prior in variants:
        earlier_search(old)
        before_change(prior)
        try:
            run_one(f"{name} [{label}]", rec, truth, pi_protocol)
        finally:
            earlier_search(False)
            before_change(False)


def run_one(name: str, rec: dict, truth: PlantParams, pi_protocol: bool) -> None:
    import resource

    head, held = split_recording(rec)
    t0 = time.process_time()
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    if pi_protocol:  # experiments/identify_pi.py's call
        res = identify([head], PlantParams(), nthread=1)
    else:  # the CLI's call with no options (`identify REC --out F`), on one thread
        res = identify([head], None, window=1.0, nthread=1, progress=PROGRESS)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    rusage = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
    total = time.process_time() - t0
    errors = relative_errors(res.params, truth)
    stages = ", ".join(f"{k} {v:.1f}" for k, v in res.timing.items())
    other = res.structure.get("other_loop")
    tried = ""
    if other:
        how = "fitted on every window" if other["fitted_on_every_window"] else "rejected on the scan windows"
        tried = (f" (the {other['loop'].upper()} loop tried: scan RSS {other['scan_rss']:.4g} vs "
                 f"{other['first_scan_rss']:.4g}, {how})")
    print(f"{name}: {len(rec['t'])} rows, {res.windows} of {res.windows_available} windows of "
          f"{res.window:g} s fitted; structure {res.params.inner_loop.upper()}{tried}")
    print(f"  CPU {total:.1f} s (getrusage {rusage:.1f} s, load {os.getloadavg()[0]:.1f})   ({stages})   "
          f"goal <= {GOAL_CPU:g} s: "
          f"{'met' if total <= GOAL_CPU else 'NOT met'}")
    print("  combinations, relative error: " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in errors.items()
                                                         if k != "measurement_delay" and math.isfinite(v)))
    note = res.structure.get("force_limit") or {}
    if res.params.inner_loop == "pi":
        print(f"  force limit {res.params.force_limit:.4g} N (truth {truth.force_limit:g} N): "
              f"{note.get('note', '')}")
    print(f"  delay {res.params.actuation_delay * 1e3:g} ms (truth {truth.actuation_delay * 1e3:g} ms)   "
          "verdict "
          f"{res.verdict} ({res.noise_ratio:.3g} x the noise floor)")
    t1 = time.process_time()
    ident, default = replay(held, res.params, 1.0).rms_theta, replay(held, PlantParams(), 1.0).rms_theta
    print(f"  held-out rms_theta {ident:.4g} rad, default plant {default:.4g} rad "
          f"(ratio {ident / default:.2f});"
          f" replay CPU {time.process_time() - t1:.1f} s")
    sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="A,B", help="hidden plants of tests/sysid_hidden.py")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--long", type=int, default=0, metavar="ROWS", help="also a recording of ROWS rows")
    ap.add_argument("--pi", default="", metavar="NAMES",
                    help="hidden PI drives of experiments/calibrate_hidden.py (NAME_exact: exact positions)")
    ap.add_argument("--earlier", action="store_true", help="also the search before issue 22's speed-up")
    ap.add_argument("--before", action="store_true",
                    help="also the code before the one-BLAS-thread and saturated-window change")
    ap.add_argument("--cli", action="store_true",
                    help="PI drives fitted as the CLI does with no option (1-s windows, no base plant)")
    ap.add_argument("--progress", action="store_true", help="progress bar on stderr")
    args = ap.parse_args()
    global PROGRESS
    PROGRESS = args.progress
    from tests.sysid_hidden import HIDDEN_PLANTS, hidden_recording, hidden_truth

    for name in filter(None, args.plants.split(",")):
        h = HIDDEN_PLANTS[name]
        rec = hidden_recording(h, args.seed, args.duration, 0.001)
        run(f"hidden plant {name} (delay {h.delay * 1e3:g} ms), {args.duration:g} s at 1 kHz", rec,
            hidden_truth(h), earlier=args.earlier, before=args.before)
    for name in filter(None, args.pi.split(",")):
        rec, truth = pi_recording(name)
        run(f"hidden PI drive {name}, 20 s at 1 kHz" + (" (the CLI's call)" if args.cli else ""), rec, truth,
            pi_protocol=not args.cli, earlier=args.earlier, before=args.before)
    if args.long:
        rec, truth = long_recording(args.long)
        run(f"long recording ({args.long} rows at 1 kHz)", rec, dataclasses.replace(truth),
            earlier=args.earlier, before=args.before)


if __name__ == "__main__":
    main()
