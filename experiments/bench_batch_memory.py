"""What the compiled batch's first touch of its row buffer costs (issue 25, the batch's periods).

The compiled batch writes every run's rows straight into one ``(11, B, n + 1)`` float64 array
(:mod:`cartpole_mj.plant.mujoco_batch_compiled`): 88 bytes per env-step, 225 MB for 512 runs of 5 s.
The ``mj_step`` floor touches no new memory. This runs the same batch (``bench_sweep.py``'s runs)
with that array freshly allocated (as always) and, in alternation in fresh processes, with an
array of the same shape touched once before the timed call (outside the timing), and prints the
periods' CPU against the floor's for each: the difference is the cost of the buffer's first touch
(page faults and zeroing; on a VM whose host backs guest memory lazily, much more than the zeroing).

    python experiments/bench_batch_memory.py [--batch 512] [--duration 2] [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path


def _one(batch: int, duration: float, pre: bool) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_sweep as bs
    import mujoco
    import numpy as np

    from cartpole_mj.compose import simulate as sim
    from cartpole_mj.plant import mujoco_batch_compiled as mbc
    from cartpole_mj.plant.model import build_model
    from cartpole_mj.sweep.runner import BATCH_MIN, run_setups

    run_setups(bs._setups(BATCH_MIN, 0.01), "batch", nthread=1)  # load the compiled code
    n = round(duration / 0.001)
    if pre:  # the row buffer touched once, outside the timing; np.empty of that shape returns it
        make = getattr(mbc, "_rows_buffer", None)
        buf = make((11, batch, n + 1)) if make is not None else np.empty((11, batch, n + 1))
        buf.reshape(-1)[::512] = 0.0
        if make is not None:  # the batch's row buffer comes from _rows_buffer: return the touched one
            mbc._rows_buffer = lambda shape: buf if shape == buf.shape else make(shape)  # type: ignore[attr-defined]
        else:  # an older tree: np.empty of that shape returns it
            real = np.empty

            class _Np:
                def __getattr__(self, k: str):  # type: ignore[no-untyped-def]
                    return getattr(np, k)

                def empty(self, shape, *a, **k):  # type: ignore[no-untyped-def]
                    return buf if shape == buf.shape else real(shape, *a, **k)
            mbc.np = _Np()  # type: ignore[assignment]
    spent: dict[str, float] = {}
    orig = mbc.run_compiled_batch

    def timed(*a, **k):  # type: ignore[no-untyped-def]
        c = time.process_time()
        try:
            return orig(*a, **k)
        finally:
            spent["periods"] = time.process_time() - c
    pick = sim._batch_callback
    sim._batch_callback = lambda *a: timed if pick(*a) is not None else None  # type: ignore[assignment]
    run_setups(bs._setups(batch, duration), "batch", nthread=1)
    m = build_model()
    d = mujoco.MjData(m)
    d.qpos[1] = 3.0
    c = time.process_time()
    mujoco.mj_step(m, d, nstep=batch * n // 4)
    floor = 4 * (time.process_time() - c)
    print(f"{'pre-touched' if pre else 'fresh      '} buffer: periods {spent['periods']:.2f} s CPU, floor "
          f"{floor:.2f} s: {spent['periods'] / floor:.2f}x the floor (load {os.getloadavg()[0]:.1f})",
          flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=512)
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--one", choices=["fresh", "pre"], help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.one:
        _one(args.batch, args.duration, args.one == "pre")
        return 0
    for _ in range(args.repeat):
        for mode in ("fresh", "pre"):
            subprocess.run([sys.executable, __file__, "--one", mode, "--batch", str(args.batch),
                            "--duration", str(args.duration)], check=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
