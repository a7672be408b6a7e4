"""The local pool's forkserver preload (:mod:`cartpole_mj.sweep._worker`) imports and warms up.

The forkserver ignores an ``ImportError`` in a preload module, so a broken import there once went
unnoticed for a whole release: here it is imported in a fresh interpreter, where any error shows.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_preload_module_imports_and_warms_up() -> None:
    code = "import cartpole_mj.sweep._worker as w; print(w.WARMED)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"

