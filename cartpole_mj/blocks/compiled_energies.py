"""The derived columns of a block of runs in one compiled pass (the batch engine's results).

:func:`~cartpole_mj.compose.simulate.with_energies` adds to a run's rows ``theta_wrapped``
(:func:`~cartpole_mj.core._math.wrap_angle`), ``E`` (4.4), ``Ebar`` (4.5), the swing-up's storage ``U``
(4.7) and the stabiliser's ``Hd``, with ~40 numpy calls and six ``sin``/``cos`` passes over each run.
:func:`derived_columns` computes them for ``(b, T)`` rows of ``b`` runs in one loop over the rows,
with one ``cos`` and one ``sin`` per row, repeating *the same float expressions in the same order*
as the pure definitions (``core.energy``, ``ExplicitSwingUp.storage``, ``PIDPBC.storage``; the
constants that the definitions multiply first are multiplied first here, in Python, as they are
there), so that every value is bit for bit the reference's (``tests/compose/test_batch_energies.py``,
on held-out gains and plants). ``cos``/``sin`` are the C library's, as numpy's float64
loops and ``math`` are on this platform; where they are not, the test says so.

Compiled storages (exact classes): :class:`~cartpole_mj.controllers.swingup.ExplicitSwingUp`,
:class:`~cartpole_mj.controllers.pid_pbc.PIDPBC`, :class:`~cartpole_mj.controllers.lqr.LQR` (with its
Riccati solution ``P``). Any other law (code 0) keeps its ``storage``
evaluated by the caller on numpy arrays.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cartpole_mj.controllers.lqr import LQR
from cartpole_mj.controllers.pid_pbc import PIDPBC
from cartpole_mj.controllers.swingup import ExplicitSwingUp

__all__ = ["derived_columns", "finite_max_abs", "pack_stabilizer_storage", "pack_swingup_storage"]

SW_EXPLICIT = 1
ST_PIDPBC = 1
ST_LQR = 2
WIDTH = 16
"""Width of a packed storage row."""
_TWO_PI = 2.0 * math.pi


def pack_swingup_storage(law: Any) -> tuple[int, list[float]]:
    """``(code, constants)`` of a swing-up law's storage (code 0: not compiled)."""
    if type(law) is not ExplicitSwingUp:
        return 0, [0.0] * WIDTH
    gn, ph = law.gains, law.physical
    l, g = ph.l, ph.g
    # energy(): l * l * td * td + 2.0 * l * c * td * xd + kc * xd * xd, g * l * (c - 1.0)
    row = [l * l, 2.0 * l, g * l, gn.kc, gn.Ebar_star, gn.kE, gn.kx, gn.KV]
    return SW_EXPLICIT, [float(v) for v in row] + [0.0] * (WIDTH - len(row))


def pack_stabilizer_storage(law: Any) -> tuple[int, list[float]]:
    """``(code, constants)`` of a stabiliser's storage (code 0: not compiled)."""
    if type(law) is LQR and law.P is not None:
        # storage: total = 0.0 * e0, then total + 0.5 * P[i][j] * e[i] * e[j] for i, j in 0..3
        return ST_LQR, [float(0.5 * law.P[i][j]) for i in range(4) for j in range(4)]
    if type(law) is not PIDPBC:
        return 0, [0.0] * WIDTH
    gn, ph = law.gains, law.physical
    l, g = ph.l, ph.g
    row = [l,
           gn.ke * gn.ku * ph.l ** 2,  # m11 = ke ku l**2 + ku ku KD lc lc
           gn.ku * gn.ku * gn.KD,
           -gn.ka * gn.ku * gn.KD,  # m12 = -ka ku KD lc
           gn.ke * gn.ka + gn.ka * gn.ka * gn.KD,  # m22
           gn.ka,  # z = ka (x_c - x_c_ref) - ku l sin
           gn.ku * l,
           gn.ke * gn.ku * g * l,  # Vd = ke ku g l (cos - 1) + 1/2 KI z z
           0.5 * gn.KI]
    return ST_PIDPBC, [float(v) for v in row] + [0.0] * (WIDTH - len(row))


def _kernel() -> Any:
    import numba

    @numba.njit(cache=True)
    def derived(theta, x_c, theta_dot, x_c_dot, x_c_ref, energy, sw_code, sw, st_code, st,
                out):  # pragma: no cover - compiled
        b, n = theta.shape
        for i in range(b):
            ll, l2, gl, kc = energy[i, 0], energy[i, 1], energy[i, 2], energy[i, 3]
            for j in range(n):
                th = theta[i, j]
                td = theta_dot[i, j]
                xd = x_c_dot[i, j]
                c = math.cos(th)
                # wrap_angle: w = np.mod(th + pi, 2 pi); w = where(w <= 0, w + 2 pi, w); w - pi
                w = np.fmod(th + math.pi, _TWO_PI)  # exact, the sign of its first argument
                if w != 0.0:
                    if w < 0.0:
                        w += _TWO_PI
                else:
                    w = 0.0
                if w <= 0.0:
                    w = w + _TWO_PI
                out[0, i, j] = w - math.pi
                # (4.4): 0.5 * (l * l * td * td + xd * xd) + g * l * (c - 1.0)
                pot = gl * (c - 1.0)
                out[1, i, j] = 0.5 * (ll * td * td + xd * xd) + pot
                # (4.5): 0.5 * (l l td td + 2 l c td xd + kc xd xd) + g l (c - 1)
                out[2, i, j] = 0.5 * (ll * td * td + l2 * c * td * xd + kc * xd * xd) + pot
                if sw_code[i] == 1:  # ExplicitSwingUp.storage (4.7)
                    e = (0.5 * (sw[i, 0] * td * td + sw[i, 1] * c * td * xd + sw[i, 3] * xd * xd)
                         + sw[i, 2] * (c - 1.0))
                    e_err = e - sw[i, 4]
                    dx = x_c[i, j] - x_c_ref[i, j]
                    out[3, i, j] = 0.5 * (sw[i, 5] * e_err * e_err + sw[i, 6] * dx * dx
                                          + sw[i, 7] * xd * xd)
                if st_code[i] == 1:  # PIDPBC.storage: 1/2 q_dot^T Md q_dot + Vd
                    lc = st[i, 0] * c
                    m11 = st[i, 1] + st[i, 2] * lc * lc
                    m12 = st[i, 3] * lc
                    kinetic = 0.5 * (m11 * td * td + 2.0 * m12 * td * xd + st[i, 4] * xd * xd)
                    z = st[i, 5] * (x_c[i, j] - x_c_ref[i, j]) - st[i, 6] * math.sin(th)
                    out[4, i, j] = kinetic + (st[i, 7] * (c - 1.0) + st[i, 8] * z * z)
                elif st_code[i] == 2:  # LQR.storage: 1/2 e^T P e, e = (wrap(theta), x_c - x_c*, rates)
                    e0, e1, e2, e3 = w - math.pi, x_c[i, j] - x_c_ref[i, j], td, xd
                    total = 0.0 * e0
                    for a in range(4):
                        ea = e0 if a == 0 else (e1 if a == 1 else (e2 if a == 2 else e3))
                        for k in range(4):
                            ek = e0 if k == 0 else (e1 if k == 1 else (e2 if k == 2 else e3))
                            total = total + st[i, 4 * a + k] * ea * ek
                    out[4, i, j] = total
    @numba.njit(cache=True)
    def max_abs(a, peak, has):  # pragma: no cover - compiled
        b, n = a.shape
        for i in range(b):
            best = -np.inf
            found = False
            for j in range(n):
                m = abs(a[i, j])
                if m < np.inf:  # finite (NaN compares false)
                    found = True
                    if m > best:
                        best = m
            peak[i] = best
            has[i] = found

    return derived, max_abs


_KERNEL: list[Any] = []


def finite_max_abs(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of the float64 ``(b, T)`` array ``a``: the largest finite ``|a|`` (``-inf`` if none)
    and whether the row has a finite value, in one pass (``simulation.metrics._batch_max_abs``; a
    maximum is exact, so equal to numpy's ``where(isfinite, |a|, -inf).max(axis=1)``)."""
    if not _KERNEL:
        _KERNEL.extend(_kernel())
    b = a.shape[0]
    peak, has = np.empty(b), np.empty(b, dtype=np.bool_)
    _KERNEL[1](np.ascontiguousarray(a, dtype=np.float64), peak, has)
    return peak, has


def derived_columns(cols: dict[str, np.ndarray], energy: np.ndarray, sw_code: np.ndarray,
                    sw: np.ndarray, st_code: np.ndarray, st: np.ndarray) -> np.ndarray:
    """``(5, b, T)``: ``theta_wrapped``, ``E``, ``Ebar``, ``U``, ``Hd`` of the ``(b, T)`` rows ``cols``
    (C-contiguous float64 ``theta``, ``x_c``, ``theta_dot``, ``x_c_dot``, ``x_c_ref``).

    ``energy`` rows ``[l * l, 2.0 * l, g * l, kc]`` of each run's nominal model (the columns ``E`` and
    ``Ebar``); ``sw_code``/``sw`` and ``st_code``/``st`` each run's packed storages
    (:func:`pack_swingup_storage`, :func:`pack_stabilizer_storage`): where a code is 0 that row of
    ``U`` / ``Hd`` is left unset for the caller.
    """
    if not _KERNEL:
        _KERNEL.extend(_kernel())
    b, n = cols["theta"].shape
    out = np.empty((5, b, n))
    _KERNEL[0](cols["theta"], cols["x_c"], cols["theta_dot"], cols["x_c_dot"], cols["x_c_ref"],
               energy, sw_code, sw, st_code, st, out)
    return out
