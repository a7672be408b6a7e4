"""``identify`` with its defaults and no base plant file on pendulums of other lengths (issue 22).

An ``excite --plateaus`` run (20 s at 1 kHz by default) on the project's plant with hidden values,
positions only, noisy and quantised (``tests.sysid_cases.positions_only``); the first 75 % fitted
with ``identify([head], PlantParams(), length_known=False)`` (what ``cartpole-mj identify REC --out F``
does without ``--base-plant-file``), one thread. Prints the CPU seconds per stage, the length rule's
outcome, the relative error of every identifiable combination, the delay, the verdict and the
held-out replay error (1-s windows) of the identified and the default plant.

    nice -n 10 python experiments/identify_length.py short long short_rod long_rod
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.combinations import relative_errors
from cartpole_mj.sysid.excite import excite
from cartpole_mj.sysid.identify import identify, split_recording
from cartpole_mj.sysid.replay import replay

PLANTS = {
    "short": PlantParams(l=0.3, m_p=0.15, r1=0.03, r2=0.9, hinge_friction=0.002, rail_friction=0.3, kv=400.0),
    "long": PlantParams(l=0.7, m_p=0.3, r1=0.05, r2=1.1, hinge_friction=0.005, rail_friction=0.35, kv=430.0),
    "short_rod": PlantParams(l=0.25, m_p=0.1, m_rod=0.04, r1=0.02, r2=1.0, hinge_friction=0.003,
                             rail_friction=0.3, kv=380.0, actuation_delay=0.003),
    "long_rod": PlantParams(l=0.9, m_p=0.2, m_rod=0.1, r1=0.05, r2=1.0, hinge_friction=0.004,
                            rail_friction=0.3, kv=450.0, actuation_delay=0.002),
}
"""Point masses (short, long: the hidden plants of experiments/calibrate_hidden.py) and rod + tip."""


def main() -> None:
    from tests.sysid_cases import positions_only

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plants", nargs="+", choices=sorted(PLANTS))
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--control-period", type=float, default=0.001)
    args = ap.parse_args()
    for name in args.plants:
        truth = PLANTS[name]
        r = excite(truth, duration=args.duration, control_period=args.control_period, seed=1,
                   plateaus=args.duration >= 10)
        rec = positions_only(r.trajectory.columns, 1)
        head, held = split_recording({c: rec[c] for c in ("t", "theta", "x_c", "v_bar")})
        t0 = time.process_time()
        res = identify([head], PlantParams(), length_known=False, nthread=1)
        cpu = time.process_time() - t0
        err = relative_errors(res.params, truth)
        print(f"{name}: CPU {cpu:.1f} s ({', '.join(f'{k} {v:.1f}' for k, v in res.timing.items())})")
        print(f"  length: {res.length['source']}, l = {res.params.l:.4g} m (truth {truth.l:g}), "
              f"fixed by convention: {res.length['fixed_by_convention']}")
        print("  " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in err.items()
                               if k not in ("ki_per_mass", "measurement_delay")))
        a, b = replay(held, res.params, 1.0).rms_theta, replay(held, PlantParams(), 1.0).rms_theta
        print(f"  delay {res.params.actuation_delay * 1e3:g} ms (truth {truth.actuation_delay * 1e3:g}), "
              f"verdict {res.verdict} ({res.noise_ratio:.3g}); held-out rms_theta {a:.4g} rad, default "
              f"plant {b:.4g} ({a / b:.2f} x)", flush=True)


if __name__ == "__main__":
    main()
