"""IDA-PBC design: conditions (6.22), Algorithm 6.1 (``K_LIN = -K_LQR``) and the 6.5.1 gain mapping.

Linearisation of the law (6.21) at ``x* = (0, x_c*, 0, 0)`` through the maps ``r = h(q)``,
``rho = dh/dq q_dot`` (thesis footnote 41), derived by hand and checked against central finite
differences of the implemented law (:func:`ida_pbc_linear_gain_fd`). With ``s = Dx - a1 + a2`` and
``det = (2 Dx - a1 + a2) a1 - Dx^2``::

    K_LIN = [ g (1 - a1 / Dx) + Kpsi s l / det,   -Kpsi Dx / det,   k s l / det,   -k Dx / det ]

(the first ``g`` comes from the constraint force ``lambda`` rotating with the rod and the change of
``lambda_d``; the rest from ``psi`` and the damping ``W = S Ku S^T``). Friction does not enter the
law, so ``r1`` only acts through ``K_LQR`` (it is in the SNF linearisation ``A``).

Algorithm 6.1 (:func:`ida_pbc_gains`): ``Kpsi = 1`` and the four equations ``K_LIN = -K_LQR`` are
solved for ``(a1, a2, Dx, k)`` with :func:`scipy.optimize.root` from a generic initial guess (the
same for every pendulum, not the answer). The unknowns are handed to the root finder as
``(alpha, sigma, beta, k) = (a1/Dx, s/Dx, -Dx/det, k)``, a bijection wherever ``Md`` is non-singular
(``det = Dx^2 ((1 + sigma) alpha - 1)``): in these variables the residual
``K_LIN(a1, a2, Dx, k) + K_LQR`` is polynomial, ``[g (1 - alpha) + Kpsi sigma l beta, Kpsi beta,
k sigma l beta, k beta] + K_LQR``, and Powell's method converges from far away, while in the raw
variables it wanders off to ``|Dx| -> inf`` from most starting points. The residual is always
evaluated through the linear gain of ``(a1, a2, Dx, k)`` itself. The equations have exactly one
solution with ``Dx != 0``, so the root is the thesis's set whenever the LQR is the thesis's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cartpole_mj.controllers.ida_pbc import IDAPBC, IDAPBCGains
from cartpole_mj.core.coords import ExplicitState, to_implicit
from cartpole_mj.core.params import ParameterError, Physical, PIDPBCGains
from cartpole_mj.design.errors import DesignError

__all__ = ["FD_STEP", "INITIAL_GUESS", "check_ida_pbc", "ida_pbc_gains", "ida_pbc_linear_gain",
           "ida_pbc_linear_gain_fd", "pid_pbc_from_ida"]

INITIAL_GUESS = (1.0, 5.0, -1.0, 1.0)
"""Generic starting point ``(a1, a2, Dx, k)`` of the Algorithm 6.1 solve (satisfies (6.22))."""

FD_STEP = 1e-5
"""Step of :func:`ida_pbc_linear_gain_fd`; see its docstring for the error bound."""


def check_ida_pbc(gains: IDAPBCGains) -> None:
    """Check the stability conditions (6.22); raise :class:`DesignError` naming the first violated.

    * ``(6.22) A > 0``: ``A = [[a1, Dx - a1], [Dx - a1, a2]]`` positive definite;
    * ``(6.22) Dx < 0``;
    * ``(6.22) Kpsi > 0``;
    * ``(6.22) Ku + Ku^T > 0``: with ``Ku = k I`` this is ``k > 0``.
    """
    a1, a2, dx = gains.a1, gains.a2, gains.Dx
    if not (a1 > 0.0 and a1 * a2 - (dx - a1) ** 2 > 0.0):
        raise DesignError("(6.22) A > 0", f"A = [[{a1:.6g}, {dx - a1:.6g}], [{dx - a1:.6g}, {a2:.6g}]] "
                          "is not positive definite")
    if not dx < 0.0:
        raise DesignError("(6.22) Dx < 0", f"Dx = {dx:.6g} must be < 0")
    if not gains.Kpsi > 0.0:
        raise DesignError("(6.22) Kpsi > 0", f"Kpsi = {gains.Kpsi:.6g} must be > 0")
    if not gains.k > 0.0:
        raise DesignError("(6.22) Ku + Ku^T > 0", f"Ku = k I with k = {gains.k:.6g}: 2 k must be > 0")


def _k_lin(a1: float, a2: float, dx: float, kpsi: float, k: float, physical: Physical) -> np.ndarray:
    l, g = physical.l, physical.g
    s = dx - a1 + a2
    det = (2.0 * dx - a1 + a2) * a1 - dx * dx
    return np.array([g * (1.0 - a1 / dx) + kpsi * s * l / det, -kpsi * dx / det,
                     k * s * l / det, -k * dx / det])


def _reduced(a1: float, a2: float, dx: float, k: float) -> tuple[float, float, float, float]:
    """``(alpha, sigma, beta, k)`` with ``alpha = a1/Dx``, ``sigma = s/Dx``, ``beta = -Dx/det``."""
    det = (2.0 * dx - a1 + a2) * a1 - dx * dx
    if dx == 0.0 or det == 0.0:
        raise DesignError("Algorithm 6.1", "initial guess gives a singular Md (Dx = 0 or det = 0)")
    return a1 / dx, (dx - a1 + a2) / dx, -dx / det, k


def _unreduced(alpha: float, sigma: float, beta: float, k: float) -> tuple[float, float, float, float]:
    """Inverse of :func:`_reduced`: ``det = Dx^2 delta``, ``delta = (1 + sigma) alpha - 1``, so
    ``Dx = -1 / (beta delta)``."""
    delta = (1.0 + sigma) * alpha - 1.0
    den = beta * delta
    dx = -1.0 / den if den != 0.0 else float("nan")
    a1 = alpha * dx
    return a1, sigma * dx - dx + a1, dx, k


def ida_pbc_linear_gain(gains: IDAPBCGains, physical: Physical | None = None) -> np.ndarray:
    """``K_LIN = d v_IDA / d x`` at ``x*`` (analytic, see the module docstring).

    ``x = (theta, x_c, theta_dot, x_c_dot)``; the law is ``v ~ K_LIN (x - x*)`` near ``x*``.
    """
    physical = physical or Physical()
    return _k_lin(gains.a1, gains.a2, gains.Dx, gains.Kpsi, gains.k, physical)


def ida_pbc_linear_gain_fd(law: IDAPBC, x_c_ref: float = 0.0, h: float = FD_STEP) -> np.ndarray:
    """``K_LIN`` by central differences of the implemented law through ``to_implicit``.

    Error bound: each entry has truncation error ``<= h^2 max|d^3 v| / 6`` and rounding error
    ``<= eps max|v| / h`` near ``x*``. For the thesis gains ``|d^3 v| < 1e4`` and ``|v| < 1`` within
    ``h = 1e-5`` of ``x*``, so the error is below ``2e-7 + 2e-11``: far under the 5e-5 that
    4-decimal agreement needs (tests compare it with the analytic gain to 1e-6).
    """
    l = law.physical.l
    x_star = np.array([0.0, x_c_ref, 0.0, 0.0])
    out = np.empty(4)
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        vp = law(to_implicit(ExplicitState(*(float(c) for c in x_star + e)), l), x_c_ref)[0]
        vm = law(to_implicit(ExplicitState(*(float(c) for c in x_star - e)), l), x_c_ref)[0]
        out[i] = (vp - vm) / (2.0 * h)
    return out


def ida_pbc_gains(K_lqr: Sequence[float] | np.ndarray, physical: Physical | None = None,
                  Kpsi: float = 1.0, initial_guess: Sequence[float] = INITIAL_GUESS,
                  check: bool = True) -> IDAPBCGains:
    """Algorithm 6.1: ``(a1, a2, Dx, k)`` with ``K_LIN(a1, a2, Dx, k; Kpsi) = -K_LQR``.

    Parameters
    ----------
    K_lqr : array_like
        ``K_LQR`` (4 entries, thesis sign: ``v = -K_LQR (x - x*)``).
    physical : Physical
        Nominal ``l, g`` (``r1`` has already shaped ``K_LQR``).
    Kpsi : float
        Fixed to 1 in the thesis.
    initial_guess : sequence of 4 floats
        Start of the root finder (default :data:`INITIAL_GUESS`, independent of the answer).
    check : bool
        Check (6.22) on the result.

    Raises
    ------
    DesignError
        ``Algorithm 6.1`` if the solve does not converge to ``|K_LIN + K_LQR| < 1e-10 |K_LQR|``;
        the violated (6.22) condition with ``check``.
    """
    physical = physical or Physical()
    target = -np.asarray(K_lqr, dtype=float).ravel()
    if target.shape != (4,) or not np.all(np.isfinite(target)):
        raise DesignError("K_LQR", f"must be 4 finite numbers, got {K_lqr!r}")
    if not (np.isfinite(Kpsi) and Kpsi > 0):
        raise DesignError("(6.22) Kpsi > 0", f"Kpsi = {Kpsi!r} must be > 0")
    scale = np.abs(target) + 1e-300
    a1g, a2g, dxg, kg = (float(c) for c in initial_guess)
    p0 = np.array(_reduced(a1g, a2g, dxg, kg))

    def residual(p: np.ndarray) -> np.ndarray:
        a1, a2, dx, k = _unreduced(*p)
        if not (np.isfinite(dx) and dx != 0.0):
            return np.full(4, 1e6)
        return (_k_lin(a1, a2, dx, Kpsi, k, physical) - target) / scale

    from scipy.optimize import root  # here: importing scipy.optimize costs ~0.2 s of CPU

    sol = root(residual, p0, method="hybr", options={"xtol": 1e-15, "maxfev": 20000})
    worst = float(np.max(np.abs(residual(sol.x))))
    if not worst < 1e-10:
        raise DesignError("Algorithm 6.1", f"K_LIN = -K_LQR not solved: {sol.message} "
                          f"(max relative residual {worst:.3g})")
    a1, a2, dx, k = (float(c) for c in _unreduced(*sol.x))
    try:
        gains = IDAPBCGains(a1=a1, a2=a2, Dx=dx, Kpsi=float(Kpsi), k=k)
    except ParameterError as exc:
        raise DesignError("Algorithm 6.1", f"solution gives a singular Md: {exc}") from exc
    if check:
        check_ida_pbc(gains)
    return gains


def pid_pbc_from_ida(gains: IDAPBCGains, physical: Physical | None = None, ka: float = 1.0,
                     normalize: bool = False) -> PIDPBCGains:
    """PID-PBC gains with the same target Hamiltonian as the IDA-PBC (thesis 6.5.1, (6.30)-(6.31)).

    ``ke = 1 / (ka (Dx - a1 + a2))``, ``ku = 1 / (ke Dx)``, ``KD = (Dx - a1) / (ku ka det)``,
    ``KI = Kpsi / (ke^2 ku^2 ka^2 det^2)``: then ``dh^T Md^-1 dh`` and ``Vd(h(q))`` equal the PID-PBC
    ``Md(q)``, ``Vd(q)`` of (4.24)-(4.25) exactly. The mapping leaves ``KP`` (the damping) free; it is
    set here so that the PID-PBC linearisation (4.32) equals the IDA-PBC's, ``KP = k Dx gamma / (ka det)``
    with ``gamma = ke + ka KD + ku KD`` (the ratio of the velocity entries then agrees by itself).

    ``normalize=True`` divides ``ke, KD, KI, KP`` by ``ke`` (the PID-PBC law (4.20) is invariant under
    that scaling, its ``Hd`` scales by ``1/ke``), giving the ``ke = 1`` form of Table 4.4.
    """
    physical = physical or Physical()
    if not (np.isfinite(ka) and ka != 0.0):
        raise DesignError("ka", f"must be a finite non-zero number, got {ka!r}")
    a1, a2, dx = gains.a1, gains.a2, gains.Dx
    det = gains.det
    s = dx - a1 + a2
    if s == 0.0:
        raise DesignError("Dx - a1 + a2", "is zero: ke = 1 / (ka (Dx - a1 + a2)) is undefined")
    ke = 1.0 / (ka * s)
    ku = 1.0 / (ke * dx)
    KD = (dx - a1) / (ku * ka * det)
    KI = gains.Kpsi / (ke * ke * ku * ku * ka * ka * det * det)
    gamma = ke + ka * KD + ku * KD
    KP = gains.k * dx * gamma / (ka * det)
    if normalize:
        KP, KI, KD, ke = KP / ke, KI / ke, KD / ke, 1.0
    return PIDPBCGains(KP=float(KP), KI=float(KI), KD=float(KD), ke=float(ke), ka=float(ka), ku=float(ku))
