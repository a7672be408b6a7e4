"""``cartpole-mj identify REC --out F`` with no option, two source trees side by side (issue 22 item 2).

Writes the recording (``experiments/bench_identify.py``'s :func:`pi_recording`: a hidden PI drive of
experiments/calibrate_hidden.py excited as ``calibrate`` does, 20 s at 1 kHz; ``NAME_exact``: exact
positions), then runs ``python -m cartpole_mj.cli identify REC --out F --json`` once per tree (each
with ``PYTHONPATH`` on it, one after the other) and prints the CPU seconds of each child process
(``getrusage(RUSAGE_CHILDREN)``: every thread, the imports and the held-out replays included), the
load average, the exit status, the verdict, the stages and the relative error of every combination.

    python experiments/bench_identify_cli.py pi_loop_exact --trees NEW_TREE,OLD_TREE
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="+", help="hidden PI drives (NAME or NAME_exact)")
    ap.add_argument("--trees", default=str(Path(__file__).resolve().parents[1]),
                    help="comma-separated source trees (each goes on PYTHONPATH in turn)")
    args = ap.parse_args()
    from cartpole_mj.schema import load_plant_file
    from cartpole_mj.sysid.combinations import relative_errors
    from experiments.bench_identify import pi_recording
    from tests.sysid_hidden import save

    with tempfile.TemporaryDirectory() as tmp:
        for name in args.names:
            cols, truth = pi_recording(name)
            rec = save(cols, Path(tmp) / f"{name}.npz")
            for tree in args.trees.split(","):
                out = Path(tmp) / "plant.toml"
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                p = subprocess.run([sys.executable, "-m", "cartpole_mj.cli", "identify", str(rec), "--out",
                                    str(out), "--json", "--accept-poor"], cwd=tree, capture_output=True,
                                   text=True, env={**os.environ, "PYTHONPATH": tree})
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
                d = json.loads(p.stdout)
                err = relative_errors(load_plant_file(out), truth)
                stages = ", ".join(f"{k} {v:.1f}" for k, v in d["timing"].items())
                load = os.getloadavg()[0]
                print(f"{name} [{tree}]: exit {p.returncode}, CPU {cpu:.1f} s (load {load:.1f}); "
                      f"verdict {d['verdict']} ({d['noise_ratio']:.3g} x the floor); {stages}")
                print("  " + ", ".join(f"{k} {100 * v:.2f} %" for k, v in err.items()
                                       if v == v and v != float("inf")))
                print(f"  force limit: {d['structure']['force_limit']['note']}", flush=True)
                out.unlink(missing_ok=True)


if __name__ == "__main__":
    main()
