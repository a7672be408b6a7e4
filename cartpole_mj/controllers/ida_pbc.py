"""Implicit algebraic IDA-PBC (6.19)-(6.21) with the constraint multiplier ``lambda_d`` (EQUATIONS.md 9).

Implicit SNF (6.4): ``r = (x_p, y_p, x_c)``, ``rho = r_dot``, ``H = 1/2 rho^T rho + g (y_p - l)``,
``b(r) = (x_p, y_p, 0)``, ``G = (-1, 0, 1)``, ``S = [G b]`` (3x2). Target system (5.3) with::

    Md  = [[a1, 0, Dx - a1], [0, Dx, 0], [Dx - a1, 0, a2]]           (constant)
    det = (2 Dx - a1 + a2) a1 - Dx^2                                  (= a1 a2 - (Dx - a1)^2)
    psi = -[(Dx - a1 + a2) x_p + Dx (x_c* - x_c)] / det
    Vd  = 1/2 Kpsi psi^2 + (g / Dx) (y_p - l),     Hd = 1/2 rho^T Md^-1 rho + Vd
    W   = S Ku S^T,  Ku = k I_2,  W1 = 0,  J = M^-1 Md = Md

``lambda_d`` follows from the target system's hidden constraint ``d/dt (b^T rho) = 0``::

    lam_d = [b^T Md dVd/dr + b^T W Md^-1 rho - (x_p_dot^2 + y_p_dot^2)] / (b^T Md b)

and the control is the least-squares solution through ``S`` of (6.21)::

    [v, lam]^T = (S^T S)^-1 S^T (dH/dr - Md dVd/dr - W Md^-1 rho + Md b lam_d)

Two denominators can vanish and are guarded (status bit 1, never a NaN/inf):

* ``b^T Md b = a1 x_p^2 + Dx y_p^2``: with ``Dx < 0 < a1`` it vanishes on the constraint circle
  where ``tan^2(theta) = -Dx / a1``; for Table 6.2 that is ``|theta| = 29.35 deg``, just inside the
  selector's 30 deg exit gate (and at 150.65 deg). Clamped to ``+-den_min_rel |Dx| l^2`` (with the
  sign of the denominator), a fraction of its upright value ``Dx l^2``.
* ``det(S^T S) = x_p^2 + 2 y_p^2`` (zero only off the constraint, at ``x_p = y_p = 0``): clamped to
  ``s_min_rel l^2``.

The scalar path is pure float arithmetic: the 3x3 / 3x2 algebra is written out and the constants
(Md, Md^-1, Md grad(psi), Md grad(y_p) g / Dx) are computed once at construction. The same code runs
on numpy arrays (a batch) through :mod:`cartpole_mj.core._math`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from cartpole_mj.core._math import guard_denominator
from cartpole_mj.core.coords import ImplicitState
from cartpole_mj.core.params import ParameterError, Physical

__all__ = ["IDAPBC", "IDAPBCGains", "md_matrix"]


@dataclass(frozen=True, slots=True)
class IDAPBCGains:
    """Gains of the algebraic IDA-PBC (6.21): ``a1, a2, Dx`` (Md), ``Kpsi`` and ``Ku = k I_2``.

    Validated to be finite with ``Md`` non-singular (``Dx != 0``, ``det != 0``); the stability
    conditions (6.22) are design checks, see :func:`cartpole_mj.design.ida_pbc.check_ida_pbc`.
    """

    a1: float
    a2: float
    Dx: float
    Kpsi: float = 1.0
    k: float = 1.0

    def __post_init__(self) -> None:
        for name in ("a1", "a2", "Dx", "Kpsi", "k"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ParameterError(name, f"must be a finite number, got {value!r}")
        if self.Dx == 0.0:
            raise ParameterError("Dx", "must be non-zero (Vd contains g / Dx)")
        if self.det == 0.0:
            raise ParameterError("a1", "Md is singular: (2 Dx - a1 + a2) a1 - Dx^2 = 0")

    @property
    def det(self) -> float:
        """``(2 Dx - a1 + a2) a1 - Dx^2 = a1 a2 - (Dx - a1)^2``: determinant of the (x_p, x_c) block."""
        return (2.0 * self.Dx - self.a1 + self.a2) * self.a1 - self.Dx * self.Dx

    @property
    def Ku(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """``Ku = k I_2``."""
        return ((self.k, 0.0), (0.0, self.k))


def md_matrix(gains: IDAPBCGains) -> tuple[tuple[float, float, float], ...]:
    """The target inertia ``Md`` of section 6.3.1 as a nested tuple (rows)."""
    a1, a2, dx = gains.a1, gains.a2, gains.Dx
    return ((a1, 0.0, dx - a1), (0.0, dx, 0.0), (dx - a1, 0.0, a2))


@dataclass(frozen=True, slots=True)
class IDAPBC:
    """Implicit algebraic IDA-PBC law (6.21) on :class:`~cartpole_mj.core.coords.ImplicitState`.

    Parameters
    ----------
    gains : IDAPBCGains
        ``a1, a2, Dx, Kpsi, k`` (Table 6.2 or Algorithm 6.1).
    physical : Physical
        Nominal ``l, g`` (friction does not enter the law).
    den_min_rel : float
        Guard of ``b^T Md b``, relative to ``|Dx| l^2`` (module docstring).
    s_min_rel : float
        Guard of ``det(S^T S)``, relative to ``l^2``.
    """

    gains: IDAPBCGains
    physical: Physical = field(default_factory=Physical)
    den_min_rel: float = 0.05
    s_min_rel: float = 1e-3
    name: str = "ida-pbc"
    coordinates: ClassVar[str] = "implicit"
    _c: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("den_min_rel", "s_min_rel"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(name, f"must be a finite number > 0, got {value!r}")
        gn = self.gains
        l, g = self.physical.l, self.physical.g
        a1, a2, dx, kpsi = gn.a1, gn.a2, gn.Dx, gn.Kpsi
        m13 = dx - a1
        det = gn.det
        s = dx - a1 + a2
        # Md^-1: the (x_p, x_c) block is [[a1, m13], [m13, a2]]^-1; the y_p entry is 1 / Dx
        i11, i13, i33, i22 = a2 / det, -m13 / det, a1 / det, 1.0 / dx
        # grad psi = (-s / det, 0, Dx / det) (constant); Md grad psi (= G for these Md, psi)
        gp1, gp3 = -s / det, dx / det
        w1, w3 = a1 * gp1 + m13 * gp3, m13 * gp1 + a2 * gp3
        # Md (0, g / Dx, 0): the gravity part of Md dVd/dr
        wg2 = dx * g / dx
        object.__setattr__(self, "_c", (
            a1, m13, dx, i11, i13, i33, i22, s, det, kpsi, gn.k, w1, w3, wg2, g, l,
            self.den_min_rel * abs(dx) * l * l, self.s_min_rel * l * l))

    def __call__(self, r: ImplicitState, x_c_ref: Any) -> tuple[Any, Any]:
        # the algebra of :meth:`evaluate` without lam (the hot path of the loop; kept equal by tests)
        x_p, y_p, x_c, xpd, ypd, xcd = r
        (a1, m13, dx, i11, i13, i33, i22, s, det, kpsi, k, w1, w3, wg2, g, _l,
         den_min, s_min) = self._c
        kp = -kpsi * (s * x_p + dx * (x_c_ref - x_c)) / det
        mv1, mv3 = kp * w1, kp * w3
        u1 = i11 * xpd + i13 * xcd
        gu = i13 * xpd + i33 * xcd - u1
        bu = x_p * u1 + y_p * (i22 * ypd)
        wu1 = k * (x_p * bu - gu)
        wu2 = k * (y_p * bu)
        bmb = a1 * x_p * x_p + dx * y_p * y_p
        if type(bmb) is float and (bmb >= den_min or bmb <= -den_min):
            hit1 = False
        else:
            bmb, hit1 = guard_denominator(bmb, den_min)
        lam_d = (x_p * (mv1 + wu1) + y_p * (wg2 + wu2) - (xpd * xpd + ypd * ypd)) / bmb
        r1 = a1 * x_p * lam_d - mv1 - wu1
        r2 = g - wg2 - wu2 + dx * y_p * lam_d
        gr = m13 * x_p * lam_d - mv3 - k * gu - r1
        bb = x_p * x_p + y_p * y_p
        det_s = bb + y_p * y_p
        if type(det_s) is float and det_s >= s_min:
            hit2 = False
        else:
            det_s, hit2 = guard_denominator(det_s, s_min)
        return (bb * gr + x_p * (x_p * r1 + y_p * r2)) / det_s, hit1 | hit2

    def evaluate(self, r: ImplicitState, x_c_ref: Any) -> tuple[Any, Any, Any, Any]:
        """``(v, lam, lam_d, guarded)``: the least-squares solution ``[v, lam]`` of (6.21), the target
        multiplier ``lam_d`` and whether a denominator was clamped."""
        x_p, y_p, x_c, xpd, ypd, xcd = r
        (a1, m13, dx, i11, i13, i33, i22, s, det, kpsi, k, w1, w3, wg2, g, _l,
         den_min, s_min) = self._c
        psi = -(s * x_p + dx * (x_c_ref - x_c)) / det
        kp = kpsi * psi
        # Md dVd/dr = Kpsi psi Md grad(psi) + Md (0, g/Dx, 0)
        mv1, mv2, mv3 = kp * w1, wg2, kp * w3
        # u = Md^-1 rho
        u1 = i11 * xpd + i13 * xcd
        u2 = i22 * ypd
        u3 = i13 * xpd + i33 * xcd
        # W u = k S S^T u = k (G (G.u) + b (b.u))
        gu = u3 - u1
        bu = x_p * u1 + y_p * u2
        wu1 = k * (-gu + x_p * bu)
        wu2 = k * (y_p * bu)
        wu3 = k * gu
        # lambda_d from d/dt (b^T rho) = 0 of the target system
        bmb, hit1 = guard_denominator(a1 * x_p * x_p + dx * y_p * y_p, den_min)
        lam_d = (x_p * mv1 + y_p * mv2 + x_p * wu1 + y_p * wu2 - (xpd * xpd + ypd * ypd)) / bmb
        # R = dH/dr - Md dVd/dr - W Md^-1 rho + Md b lam_d,  dH/dr = (0, g, 0)
        r1 = -mv1 - wu1 + a1 * x_p * lam_d
        r2 = g - mv2 - wu2 + dx * y_p * lam_d
        r3 = -mv3 - wu3 + m13 * x_p * lam_d
        # (S^T S)^-1 S^T R with S^T S = [[2, -x_p], [-x_p, |b|^2]], det(S^T S) = x_p^2 + 2 y_p^2
        det_s, hit2 = guard_denominator(x_p * x_p + 2.0 * y_p * y_p, s_min)
        gr = r3 - r1
        br = x_p * r1 + y_p * r2
        v = ((x_p * x_p + y_p * y_p) * gr + x_p * br) / det_s
        lam = (x_p * gr + 2.0 * br) / det_s
        return v, lam, lam_d, hit1 | hit2

    def psi(self, r: ImplicitState, x_c_ref: Any) -> Any:
        """``psi(r) = -[(Dx - a1 + a2) x_p + Dx (x_c* - x_c)] / det``."""
        c = self._c
        return -(c[7] * r[0] + c[2] * (x_c_ref - r[2])) / c[8]

    def potential(self, r: ImplicitState, x_c_ref: Any) -> Any:
        """Target potential ``Vd = 1/2 Kpsi psi^2 + (g / Dx) (y_p - l)``."""
        c = self._c
        p = self.psi(r, x_c_ref)
        return 0.5 * c[9] * p * p + (c[14] / c[2]) * (r[1] - c[15])

    def storage(self, r: ImplicitState, x_c_ref: Any) -> Any:
        """``Hd = 1/2 rho^T Md^-1 rho + Vd``."""
        _, _, _, xpd, ypd, xcd = r
        c = self._c
        i11, i13, i33, i22 = c[3], c[4], c[5], c[6]
        kinetic = 0.5 * (i11 * xpd * xpd + 2.0 * i13 * xpd * xcd + i33 * xcd * xcd + i22 * ypd * ypd)
        return kinetic + self.potential(r, x_c_ref)
