"""LQR design on the SNF linearisation (4.34)-(4.39), with python-control."""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from cartpole_mj.core.params import Physical
from cartpole_mj.design.errors import DesignError
from cartpole_mj.plant.snf import linearization

__all__ = ["THESIS_Q", "THESIS_R", "LQRDesign", "lqr_design"]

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
        K, P, poles = control.lqr(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        raise DesignError("LQR (4.34)", f"no stabilising solution of the Riccati equation for "
                          f"Q = {np.diag(Q).tolist()}, R = {float(R[0, 0])}: "
                          + " ".join(str(exc).split())) from exc
    order = np.lexsort((np.imag(poles), np.real(poles)))
    return LQRDesign(K=np.asarray(K), P=np.asarray(P), poles=np.asarray(poles)[order], A=A, B=B)
