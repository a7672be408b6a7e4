"""CPU accounting of the local pool measured from outside (issue 25), for any version of the sweep.

Runs one sweep (``N`` runs of ``DURATION`` s in chunks of 64, the bench_sweep spec) in-process and on
2 local workers, alternated twice, after warming the forkserver, and prints per sweep: wall time,
the driver's CPU (``time.process_time``), the chunks' CPU as the sweep reports it
(``cpu_time_s``) and the workers' CPU read from ``/proc`` every 0.1 s (the forkserver's children;
the last 0.1 s of a worker can be missed). It reads ``SweepResult.accounting`` where the sweep has
it, so the same command measures the code before and after a change (``git checkout``)::

    PYTHONPATH=. python experiments/bench_pool_cpu.py [N] [DURATION]     # default 512 runs of 2 s
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing.forkserver as fsv
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_sweep

from cartpole_mj.sweep import run_sweep


class _WorkerCpu:
    """CPU seconds of the forkserver's children, sampled from /proc in a thread."""

    def __init__(self) -> None:
        self.cpu: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        tick = os.sysconf("SC_CLK_TCK")
        while not self._stop.is_set():
            pid = getattr(fsv._forkserver, "_forkserver_pid", None)
            kids: list[str] = []
            if pid:
                with contextlib.suppress(OSError):
                    kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
            for c in kids:
                try:
                    f = Path(f"/proc/{c}/stat").read_text().rsplit(")", 1)[1].split()
                    self.cpu[int(c)] = (int(f[11]) + int(f[12])) / tick
                except (OSError, IndexError, ValueError):
                    pass
            self._stop.wait(0.1)

    def total(self) -> float:
        self._stop.set()
        self._thread.join()
        return sum(self.cpu.values())


def one(workers: int, spec: object) -> dict[str, object]:
    """One sweep, measured."""
    with tempfile.TemporaryDirectory() as tmp:
        sampler = _WorkerCpu()
        c0, t0 = time.process_time(), time.perf_counter()
        res = run_sweep(spec, Path(tmp) / "o", workers=workers, progress=False, quiet=True, maps=False)
        wall, driver, workers_cpu = time.perf_counter() - t0, time.process_time() - c0, sampler.total()
    acc = {k: v for k, v in getattr(res, "accounting", {}).items() if k != "pids"}
    return {"workers": workers, "wall_s": round(wall, 2), "driver_cpu_s": round(driver, 2),
            "chunk_cpu_s": round(res.cpu_time_s, 2), "proc_worker_cpu_s": round(workers_cpu, 2),
            "load": round(os.getloadavg()[0], 1),
            "accounting": {k: round(v, 3) if isinstance(v, float) else v for k, v in acc.items()}}


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 512
    duration = float(sys.argv[2]) if len(sys.argv) > 2 else 2.0
    t0 = time.perf_counter()
    one(2, bench_sweep._spec(4, 0.01, 1, "warm"))  # the forkserver imports and warms up (untimed)
    print(json.dumps({"forkserver_start_s": round(time.perf_counter() - t0, 2)}), flush=True)
    spec = bench_sweep._spec(n, duration, 64, "par")
    for _ in range(2):
        for workers in (1, 2):
            if hasattr(bench_sweep, "_cold_caches"):  # this version empties caches before each sweep
                bench_sweep._cold_caches()
            print(json.dumps(one(workers, spec)), flush=True)


if __name__ == "__main__":
    main()
