"""Where a machine's CPU went while a command ran: ``/proc/stat`` (user, system, idle, iowait, steal
of all cores) and the command's own CPU (its process tree, ``resource.getrusage``), sampled each
second (Linux only).

Used to read ``bench_sweep.py``'s ``cores busy`` figure: if the host steals the cores (``steal``) or
other jobs hold them (``user`` beyond the command's own), a pool's workers cannot get 90 % of the
cores however they are scheduled; if the cores sit ``idle`` while the pool runs, the pool waits
(between chunks, on its parent).

    python experiments/cpu_steal.py -- python experiments/bench_sweep.py --chunks 8
"""

from __future__ import annotations

import itertools
import os
import resource
import subprocess
import sys
import threading
import time


def _stat() -> list[int]:
    with open("/proc/stat") as f:
        return [int(v) for v in f.readline().split()[1:9]]  # user nice system idle iowait irq softirq steal


def main(argv: list[str]) -> int:
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    if not argv:
        print(__doc__)
        return 2
    hz = os.sysconf("SC_CLK_TCK")
    ncpu = os.cpu_count() or 1
    samples: list[tuple[float, list[int]]] = []
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            samples.append((time.monotonic(), _stat()))
            done.wait(1.0)

    th = threading.Thread(target=sample, daemon=True)
    s0, t0 = _stat(), time.monotonic()
    load0 = os.getloadavg()[0]
    th.start()
    rc = subprocess.call(argv)
    done.set()
    th.join()
    s1, t1 = _stat(), time.monotonic()
    own = resource.getrusage(resource.RUSAGE_CHILDREN)
    d = [b - a for a, b in zip(s0, s1, strict=True)]
    total = sum(d) or 1
    names = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    wall = t1 - t0
    print(f"cpu_steal: {wall:.1f} s wall on {ncpu} cores, 1-min load {load0:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after", file=sys.stderr)
    print("cpu_steal: all cores  " + ", ".join(f"{n} {100 * v / total:.0f} %" for n, v in
                                               zip(names, d, strict=True) if v), file=sys.stderr)
    mine = own.ru_utime + own.ru_stime
    busy = 100 * (d[0] + d[1] + d[2] + d[5] + d[6]) / total
    print(f"cpu_steal: the command's processes {mine:.1f} s CPU = {100 * mine / (ncpu * wall):.0f} % of "
          f"the cores; everything else busy {busy - 100 * mine * hz / total:.0f} %", file=sys.stderr)
    worst = []
    for (_, a), (_, b) in itertools.pairwise(samples):
        dd = [y - x for x, y in zip(a, b, strict=True)]
        tt = sum(dd) or 1
        worst.append((100 * dd[7] / tt, 100 * dd[3] / tt))
    if worst:
        st = sorted(w[0] for w in worst)
        idle = sorted(w[1] for w in worst)
        print(f"cpu_steal: per second: steal median {st[len(st) // 2]:.0f} %, max {st[-1]:.0f} %; "
              f"idle median {idle[len(idle) // 2]:.0f} %, max {idle[-1]:.0f} %", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
