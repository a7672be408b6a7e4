"""Wall time of a 30-s default run with and without rerun logging to a file (goal: ratio <= 1.25).

Usage: ``python experiments/bench_rerun.py [--duration 30] [--repeat 3] [--json]``.
"""

from __future__ import annotations

import sys

from cartpole_mj.bench_rerun import main

if __name__ == "__main__":
    sys.exit(main())
