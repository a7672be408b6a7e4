"""``identify`` with no options on hidden PI drives (issue 22, the PI-drive goal): the numbers of
docs/notes/sysid.md, "Measured on PI drives".

Each plant is the project's MuJoCo plant with a PI velocity loop (hidden values: the ``pi_loop`` and
``pi_rod_delay`` plants of experiments/calibrate_hidden.py), excited as ``calibrate`` does without a
base plant file (``excite`` with the default plant's limits, the constant-speed moves, seed 0, 20 s
at 1 kHz), recorded positions only, noisy and quantised (:func:`tests.sysid_cases.positions_only`,
seed 3). The fit sees the first 75 % (``identify([head], PlantParams())``: the defaults); printed:
CPU seconds of the process (all threads) and per stage, the structure, the verdict, the combinations'
errors, the force limit's note, and the held-out rms_theta of the identified and the default plant.

Run: ``python experiments/identify_pi.py [--plants pi_loop,pi_rod_delay] [--exact]`` (``--exact``:
the emulator's exact positions instead of the noisy ones).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.sysid.combinations import relative_errors
from cartpole_mj.sysid.excite import excite
from cartpole_mj.sysid.identify import identify, split_recording
from cartpole_mj.sysid.replay import replay

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments.calibrate_hidden import HIDDEN


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="pi_loop,pi_rod_delay")
    ap.add_argument("--exact", action="store_true", help="exact positions (no noise, no quantisation)")
    args = ap.parse_args(argv)
    from tests.sysid_cases import positions_only

    for name in args.plants.split(","):
        h = HIDDEN[name]
        r = excite(PlantParams(), 20.0, 0.001, nudge=1.0, seed=0, plant=MuJoCoPlant(h, 0.001), plateaus=True)
        cols = r.trajectory.columns if args.exact else positions_only(r.trajectory.columns, 3)
        rec = {k: np.asarray(cols[k]) for k in ("t", "theta", "x_c", "v_bar")}
        head, held = split_recording(rec)
        cpu = time.process_time()
        res = identify([head], PlantParams())
        cpu = time.process_time() - cpu
        err = relative_errors(res.params, h)
        worst = max(err, key=err.get)
        ident, default = replay(held, res.params, 1.0).rms_theta, replay(held, PlantParams(), 1.0).rms_theta
        print(f"{name}: CPU {cpu:.1f} s {({k: round(v, 1) for k, v in res.timing.items()})}")
        print(f"  structure {res.params.inner_loop.upper()} {res.params.actuation_delay * 1e3:g} ms, verdict "
              f"{res.verdict} ({res.noise_ratio:.3g} x noise), worst {worst} {100 * err[worst]:.2f} %")
        print("  errors " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in err.items()))
        print(f"  force limit: {res.structure['force_limit']['note']}")
        print(f"  held-out rms_theta {ident:.4f} / default {default:.4f} rad ({ident / default:.2f} x)",
              flush=True)


if __name__ == "__main__":
    main()
