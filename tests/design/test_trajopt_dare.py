"""The upright gain of a plan exists on every plant (issue 23, item 3): where the DARE has no
stabilising solution (a mode on the unit circle the input cannot reach, e.g. a joint held by dry
friction in the linearisation at rest), :func:`trajopt._dare_gain` iterates the Riccati difference
equation instead of failing the design (a sweep of the realistic P-loop envelope stopped on one
such plant)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from cartpole_mj.design import trajopt


def test_the_dare_gain_exists_with_an_unreachable_mode_on_the_unit_circle() -> None:
    A = np.array([[1.0, 0.0], [0.0, 1.002]])  # mode 0: eigenvalue 1, not reached by B
    B = np.array([0.0, 0.001])
    Q = np.eye(2)
    with pytest.raises((np.linalg.LinAlgError, ValueError)):
        scipy.linalg.solve_discrete_are(A, B[:, None], Q * 0.001, np.array([[0.02 * 0.001]]))
    K, P = trajopt._dare_gain(A, B, Q, 0.02, 0.001)
    assert np.isfinite(K).all() and np.isfinite(P).all() and K[0] == 0.0
    assert abs(1.002 - 0.001 * K[1]) < 1.0  # the reachable mode is stabilised


def test_a_solvable_dare_is_unchanged() -> None:
    A = np.array([[1.0, 0.001], [0.002, 1.0]])
    B = np.array([0.0, 0.001])
    Q = np.eye(2)
    _, P = trajopt._dare_gain(A, B, Q, 0.02, 0.001)
    P_ref = scipy.linalg.solve_discrete_are(A, B[:, None], Q * 0.001, np.array([[0.02 * 0.001]]))
    assert np.array_equal(P, P_ref)
