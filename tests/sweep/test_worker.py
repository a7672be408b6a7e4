"""The local pool's forkserver preload (:mod:`cartpole_mj.sweep._worker`) imports and warms up.

The forkserver ignores an ``ImportError`` in a preload module, so a broken import there once went
unnoticed for a whole release: here it is imported in a process of its own, where any error shows
(forked from the warm interpreter of ``tests/warm.py``, which has not imported it: its imports and
the warm-up run here).
"""

from __future__ import annotations

import os
from pathlib import Path

from tests import warm

ROOT = Path(__file__).resolve().parents[2]


def test_the_preload_module_imports_and_warms_up() -> None:
    code = ("import sys\nassert 'cartpole_mj.sweep._worker' not in sys.modules\n"
            "import cartpole_mj.sweep._worker as w; print(w.WARMED)")
    out = warm.run_python(code, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"

