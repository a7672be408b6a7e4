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

    nice -n 10 python experiments/bench_identify.py                # plants A and B
    nice -n 10 python experiments/bench_identify.py --long 2000000 --plants ''
"""

from __future__ import annotations

import argparse
import dataclasses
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


def run(name: str, rec: dict, truth: PlantParams) -> None:
    head, held = split_recording(rec)
    t0 = time.process_time()
    res = identify([head], None, window=1.0, nthread=1)
    total = time.process_time() - t0
    errors = relative_errors(res.params, truth)
    stages = ", ".join(f"{k} {v:.1f}" for k, v in res.timing.items())
    print(f"{name}: {len(rec['t'])} rows, {res.windows} of {res.windows_available} windows fitted")
    print(f"  CPU {total:.1f} s   ({stages})")
    print("  combinations, relative error: " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in errors.items()
                                                         if k not in ("ki_per_mass", "measurement_delay")))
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
    args = ap.parse_args()
    from tests.sysid_hidden import HIDDEN_PLANTS, hidden_recording, hidden_truth

    for name in filter(None, args.plants.split(",")):
        h = HIDDEN_PLANTS[name]
        rec = hidden_recording(h, args.seed, args.duration, 0.001)
        run(f"hidden plant {name} (delay {h.delay * 1e3:g} ms), {args.duration:g} s at 1 kHz", rec,
            hidden_truth(h))
    if args.long:
        rec, truth = long_recording(args.long)
        run(f"long recording ({args.long} rows at 1 kHz)", rec, dataclasses.replace(truth))


if __name__ == "__main__":
    main()
