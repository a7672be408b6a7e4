"""Wall time of a 30-s default run with and without rerun logging to a file (goal: ratio <= 1.25).

Usage: ``python experiments/bench_rerun.py [--duration 30] [--repeat 3] [--json]`` (the implementation
is ``benchmarks/bench_rerun.py``).
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

if __name__ == "__main__":
    sys.argv[0] = str(Path(__file__).resolve().parents[1] / "benchmarks" / "bench_rerun.py")
    runpy.run_path(sys.argv[0], run_name="__main__")
