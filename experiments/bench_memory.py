"""Peak RSS of ``cartpole-mj run --duration D --json`` (no ``--out``), one fresh process per duration.

Usage: ``python experiments/bench_memory.py 60 600 3600`` (docs/notes/hardening.md, "Long runs
stream to disk"). Goal: the 3600-s run within 1.5x of the 60-s run's peak.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time


def peak_rss_mb(duration: str) -> tuple[float, float, dict]:
    """Peak RSS [MB], wall time [s] and the metrics of one ``run --duration duration --json``."""
    code = ("import resource, sys; from cartpole_mj.cli import main; "
            f"rc = main(['run', '--duration', {duration!r}, '--json']); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); sys.exit(rc)")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    return int(proc.stderr.split()[-1]) / 1024.0, wall, json.loads(proc.stdout)


def main(durations: list[str]) -> None:
    """Print one line per duration and the ratio of the longest run's peak to the first's."""
    peaks = []
    for d in durations:
        rss, wall, m = peak_rss_mb(d)
        peaks.append(rss)
        print(f"duration {d} s: peak RSS {rss:.1f} MB, wall {wall:.1f} s, switch {m['switch_time']}, "
              f"stabilized {m['stabilized']}", flush=True)
    if len(peaks) > 1:
        print(f"ratio {durations[-1]} s / {durations[0]} s: {peaks[-1] / peaks[0]:.2f}x (goal <= 1.5x)")


if __name__ == "__main__":
    main(sys.argv[1:] or ["60", "600"])
