"""LQR design on the SNF linearisation (4.34)-(4.39): python-control's ``lqr``, computed the way it
computes it.

Without slycot (not a dependency), ``control.lqr(A, B, Q, R)`` is exactly
``X = scipy.linalg.solve_continuous_are(A, B, Q, R)``, ``K = numpy.linalg.solve(R, B.T @ X)``, the
closed-loop poles ``numpy.linalg.eig(A - B @ K)`` (python-control 0.10, ``mateqn.care`` with
``method="scipy"``). :func:`riccati_lqr` does those three steps itself, so a design does not import
python-control and scipy.signal (1.8 s of CPU on a loaded 2-core machine, a third of
``cartpole-mj run --swingup optimal`` from an empty cache; issue 25). With slycot installed
python-control would solve with slycot instead: then ``control.lqr`` is called, as before. A test
checks that both give the same ``K``, ``P`` and poles bit for bit.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import numpy as np

from cartpole_mj.core.params import Physical
from cartpole_mj.design.errors import DesignError
from cartpole_mj.plant.snf import linearization

__all__ = ["THESIS_Q", "THESIS_R", "LQRDesign", "lqr_design", "riccati_lqr"]

THESIS_Q = np.diag([1.0, 60.0, 1.0, 12.0])
"""State weight of (4.37)."""
THESIS_R = np.array([[1.0]])
"""Input weight of (4.37)."""


@dataclass(frozen=True)
class LQRDesign:
    """Result of :func:`lqr_design`: ``K`` (1x4, ``v = -K x``), Riccati ``P`` and closed-loop poles."""

    K: np.ndarray
    P: np.ndarray
    poles: np.ndarray
    A: np.ndarray
    B: np.ndarray

    @property
    def k_tuple(self) -> tuple[float, float, float, float]:
        """``K`` as a tuple of four floats (what the pure LQR law holds)."""
        k = [float(c) for c in np.asarray(self.K).ravel()]
        return k[0], k[1], k[2], k[3]


def riccati_lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(K, P, poles)`` of the continuous LQR problem, as ``control.lqr(A, B, Q, R)`` returns them.

    Where python-control would use slycot (installed), it is called; else its scipy path, step for
    step (module docstring): the same checks (square, symmetric weights within one ``eps``, matching
    shapes; a ``ValueError`` each), the same solver calls on the same arrays.
    """
    if importlib.util.find_spec("slycot") is not None:  # pragma: no cover - slycot is not a dependency
        import control

        return control.lqr(A, B, Q, R)
    import scipy.linalg

    A, B = np.array(A, ndmin=2, dtype=float), np.array(B, ndmin=2, dtype=float)
    Q, R = np.array(Q, ndmin=2, dtype=float), np.array(R, ndmin=2, dtype=float)
    n, m = A.shape[0], B.shape[1]
    for M, rows, cols, name in ((A, n, n, "A"), (B, n, m, "B"), (Q, n, n, "Q"), (R, m, m, "R")):
        if M.shape != (rows, cols):
            raise ValueError(f"Incompatible dimensions of {name} matrix; expected ({rows}, {cols}) but "
                             f"found {M.shape}")
        if name in ("Q", "R") and not (np.finfo(M.dtype).eps > (M - M.T)).all():
            raise ValueError(f"{name} must be a symmetric matrix")
    X = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ X)
    poles, _ = np.linalg.eig(A - B @ K)
    return K, X, poles


def lqr_design(physical: Physical | None = None, Q: np.ndarray | None = None,
               R: np.ndarray | None = None) -> LQRDesign:
    """Solve the continuous ARE for the SNF linearisation ``(A, B)`` of (4.31).

    Parameters
    ----------
    physical : Physical
        ``l, g, r1`` (nominal). Defaults to the thesis rig.
    Q, R : array_like
        Weights; defaults ``diag(1, 60, 1, 12)`` and ``1`` (4.37).

    Returns
    -------
    LQRDesign
        ``K_LQR`` in the thesis convention (4.38)/(4.39): ``v = -K_LQR (x - x*)``.
    """
    physical = physical or Physical()
    A, B = linearization(physical)
    Q = THESIS_Q if Q is None else np.asarray(Q, dtype=float)
    R = THESIS_R if R is None else np.atleast_2d(np.asarray(R, dtype=float))
    try:
        K, P, poles = riccati_lqr(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        raise DesignError("LQR (4.34)", f"no stabilising solution of the Riccati equation for "
                          f"Q = {np.diag(Q).tolist()}, R = {float(R[0, 0])}: "
                          + " ".join(str(exc).split())) from exc
    order = np.lexsort((np.imag(poles), np.real(poles)))
    return LQRDesign(K=np.asarray(K), P=np.asarray(P), poles=np.asarray(poles)[order], A=A, B=B)
