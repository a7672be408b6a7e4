"""The LQR design without python-control (issue 25: the design path does not import it): the same
``K``, ``P`` and poles as ``control.lqr``, bit for bit, on held-out plants and weights, and the same
errors for weights with no stabilising solution."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from cartpole_mj.core.params import Physical
from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.lqr import THESIS_Q, THESIS_R, lqr_design, riccati_lqr
from cartpole_mj.plant.snf import linearization


def test_riccati_lqr_is_control_lqr_bit_for_bit() -> None:
    rng = np.random.default_rng(2512)
    cases = [(Physical(), THESIS_Q, THESIS_R)]
    for _ in range(60):
        ph = Physical(l=float(rng.uniform(0.1, 2.0)), g=float(rng.uniform(1.0, 20.0)),
                      r1=float(rng.uniform(0.0, 0.5)))
        cases.append((ph, np.diag(rng.uniform(1e-3, 1e3, 4)), np.array([[rng.uniform(1e-2, 10.0)]])))
    for ph, Q, R in cases:
        A, B = linearization(ph)
        for got, want in zip(riccati_lqr(A, B, Q, R), control.lqr(A, B, Q, R), strict=True):
            assert got.dtype == np.asarray(want).dtype and np.array_equal(got, want, equal_nan=True)
    d = lqr_design()
    K, P, _ = control.lqr(*linearization(Physical()), THESIS_Q, THESIS_R)
    assert np.array_equal(d.K, K) and np.array_equal(d.P, P)


@pytest.mark.parametrize(("Q", "R", "match"), [
    (np.diag([1.0, 1.0, 1.0, 1.0]), np.zeros((1, 1)), "singular"),
    (np.diag([1.0, 1.0, 1.0, 1.0]), -np.eye(1), "Hamiltonian"),
    (np.diag([np.nan, 1.0, 1.0, 1.0]), np.eye(1), "symmetric"),
])
def test_no_stabilising_solution_is_one_design_error(Q: np.ndarray, R: np.ndarray, match: str) -> None:
    with pytest.raises(DesignError, match=match):
        lqr_design(Physical(), Q, R)


def test_the_design_does_not_import_python_control() -> None:
    """Nor scipy.optimize (the swing-up check and the IDA-PBC matching import it when they run)."""
    code = ("import sys; from cartpole_mj.design.lqr import lqr_design; lqr_design(); "
            "from cartpole_mj.compose import simulate; print(sorted(m for m in sys.modules "
            "if m == 'control' or m.startswith(('control.', 'scipy.signal', 'scipy.optimize'))))")
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         check=True,
                         env={**os.environ, "PYTHONPATH": str(root)})
    assert out.stdout.strip().splitlines()[-1] == "[]"
