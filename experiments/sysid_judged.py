"""Issue 11's judged identification cases: hidden plants, positions only (docs/notes/sysid.md).

Cases (tests/sysid_cases.py):

* ``emulator``: the hidden plant file HIDDEN_EMULATOR (P loop, m_rod, dry friction, 2-period delay)
  behind ``cartpole-mj emulate --lockstep``, recorded by ``cartpole-mj excite --rig``;
* ``independent``: the hand-written MJCF tests/data/independent_cartpole.xml (P loop, 2-period delay);
* ``pi``: the hidden PI drive HIDDEN_PI behind the emulator, its force limit reached; only the loop
  fields are fitted (kv, ki, force_limit), the rest from a base plant that knows them.

For each case and seed: a ``DURATION``-s excitation (by default ``excite(..., plateaus=True)``, 14 s:
a 5.6-s multisine, constant-speed moves at 3 speeds, the free swing; ``--no-plateaus``: the 12-s
multisine + free swing of the first table), noise (1e-3 rad, 1e-4 m) and quantisation
(4096 counts/rev, 20 um); the first 75 % fitted from the default plant (m_c, l and the limits
known), the last 25 % held out. Prints per field the relative error and the 1-sigma interval, the
delay error in control periods, and the held-out ``replay`` rms_theta over 2-s windows of the
identified and of the default plant.

Run: ``nice -n 10 python experiments/sysid_judged.py [--duration 14] [--no-plateaus]
[--cases emulator,independent,pi] [SEEDS...]`` (several minutes per case and seed on one core).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))  # this checkout: its package and tests/sysid_cases.py

from cartpole_mj.core.params import PlantParams  # noqa: E402
from cartpole_mj.schema import save_plant_file  # noqa: E402
from cartpole_mj.sysid.identify import identify, split_recording  # noqa: E402
from cartpole_mj.sysid.replay import replay  # noqa: E402
from tests.sysid_cases import (  # noqa: E402
    HIDDEN_EMULATOR,
    HIDDEN_PI,
    INDEPENDENT_TRUTH,
    emulator_recording,
    independent_recording,
)

P_FIT = ("m_p", "m_rod", "r1", "r2", "hinge_friction", "rail_friction", "kv")
PI_FIT = ("kv", "ki", "force_limit")
DELAYS = (0, 1, 2, 3, 4)


def case(name: str, seed: int, duration: float, tmp: Path,
         plateaus: bool = True) -> tuple[PlantParams, dict, PlantParams, tuple, tuple]:
    """(truth, recording, base plant, fit fields, delay candidates) of one case."""
    if name == "independent":
        truth = INDEPENDENT_TRUTH
        rec = independent_recording(seed, duration, plateaus)
        return truth, rec, PlantParams(m_c=truth.m_c), P_FIT, DELAYS
    truth = HIDDEN_EMULATOR if name == "emulator" else HIDDEN_PI
    plant_file = save_plant_file(truth, tmp / f"{name}.toml")
    rec = emulator_recording(plant_file, tmp / f"{name}-{seed}", seed, duration, processes=True,
                             plateaus=plateaus)
    if name == "emulator":
        return truth, rec, PlantParams(), P_FIT, DELAYS
    base = dataclasses.replace(truth, kv=325.0, ki=100.0, force_limit=60.0)
    return truth, rec, base, PI_FIT, ()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("seeds", type=int, nargs="*", default=[1, 2, 3])
    ap.add_argument("--duration", type=float, default=None,
                    help="recording length [s] (default 14 with the plateaus, 12 without)")
    ap.add_argument("--no-plateaus", action="store_true",
                    help="the multisine + free swing only (the excitation of the first table)")
    ap.add_argument("--cases", default="emulator,independent,pi")
    args = ap.parse_args()
    plateaus = not args.no_plateaus
    duration = args.duration or (14.0 if plateaus else 12.0)
    with tempfile.TemporaryDirectory() as d:
        for name in args.cases.split(","):
            for seed in args.seeds:
                t0 = time.perf_counter()
                truth, rec, base, fit, delays = case(name, seed, duration, Path(d), plateaus)
                head, held = split_recording(rec)
                res = identify([head], base, fit, window=1.0, delay_periods=delays)
                errs = " ".join(f"{k} {100 * (v / getattr(truth, k) - 1):+.1f}% "
                                f"(+-{100 * res.rel_sigma[k]:.1f})" for k, v in res.estimates.items())
                derr = (res.params.actuation_delay - truth.actuation_delay) / res.control_period
                ident = replay(held, res.params, 2.0).rms_theta
                default = replay(held, PlantParams(), 2.0).rms_theta
                print(f"{name} seed {seed}: {errs}; delay error {derr:+.0f} periods")
                print(f"  fit rms_theta {res.rms_theta:.2e} rad; held-out rms_theta (2-s windows) identified "
                      f"{ident:.2e} rad, default plant {default:.2e} rad; {time.perf_counter() - t0:.0f} s",
                      flush=True)


if __name__ == "__main__":
    main()
