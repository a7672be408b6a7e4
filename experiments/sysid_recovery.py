"""Recovery errors of ``identify`` on hidden plants (docs/notes/sysid.md).

For each seed: a 12-s ``excite`` run on the hidden plant of tests/sysid/test_identify.py (m_p 0.3,
r2 1.5, hinge_friction 0.005, rail_friction 0.3, kv 500), positions only with noise (1e-3 rad,
1e-4 m) and quantisation (4096 counts/rev, 20 um), the first 75 % fitted from the default plant,
the last 25 % held out; prints relative errors, 1-sigma relative intervals and held-out rms_theta.

Run: ``python experiments/sysid_recovery.py [SEEDS...]`` (about 30 s per seed on one core).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.sysid_cases

from test_identify import TRUE, recording

from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.identify import identify, split_recording
from cartpole_mj.sysid.replay import replay


def main(seeds: list[int]) -> None:
    for seed in seeds:
        t0 = time.perf_counter()
        fit, held = split_recording(recording(TRUE, seed=seed))
        res = identify([fit], PlantParams(), window=1.0)
        errs = " ".join(f"{k} {100 * (v / getattr(TRUE, k) - 1):+.1f}% (+-{100 * res.rel_sigma[k]:.1f})"
                        for k, v in res.estimates.items())
        print(f"seed {seed}: {errs}")
        print(f"  fit rms_theta {res.rms_theta:.2e} rad, rms_x_c {res.rms_x_c:.2e} m; held-out rms_theta "
              f"{replay(held, res.params, 1.0).rms_theta:.2e} rad (default plant "
              f"{replay(held, PlantParams(), 1.0).rms_theta:.2e}); {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1, 2, 3])
