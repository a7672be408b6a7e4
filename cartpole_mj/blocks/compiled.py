"""One control period in compiled code: selector, active law, integrator (and the state estimate).

The pure-Python blocks (:mod:`cartpole_mj.blocks.selector`, :mod:`cartpole_mj.controllers`,
:mod:`cartpole_mj.blocks.integrator`, :mod:`cartpole_mj.blocks.estimator`) stay the definition. This
module compiles *the same float arithmetic* with numba (``njit``, ``cache=True``): each kernel below
repeats the float path of its block expression by expression, in the same order, so that the
compiled period is bit for bit the reference period (``tests/blocks/test_compiled.py`` checks it
with hypothesis on held-out states, gains and plants; docs/notes/compiled.md says why numba and what
it costs).

A scheme is *packed* into arrays (:func:`compile_scheme`): integer codes of its blocks and their
constants as float64 rows, so that one compiled function serves every scheme and ``cache=True``
keeps it on disk between processes (nothing scheme-specific is baked into the machine code). The
state of the diagram (mode, integrator, last ``v``, estimate) lives in a float64 array owned by the
:class:`CompiledScheme` and is copied from / to the :class:`~cartpole_mj.blocks.scheme.ControlScheme`
around a compiled stretch (:meth:`CompiledScheme.load`, :meth:`CompiledScheme.store`).

Compiled blocks (exact classes; a subclass or any other block keeps the reference path):
selectors :class:`~cartpole_mj.blocks.selector.Selector`,
:class:`~cartpole_mj.blocks.selector.BasinSelector`; laws
:class:`~cartpole_mj.controllers.swingup.ExplicitSwingUp`,
:class:`~cartpole_mj.controllers.implicit_swingup.ImplicitSwingUp`,
:class:`~cartpole_mj.controllers.pid_pbc.PIDPBC`, :class:`~cartpole_mj.controllers.lqr.LQR`,
:class:`~cartpole_mj.controllers.ida_pbc.IDAPBC`,
:class:`~cartpole_mj.controllers.energy_pumping.EnergyPumpingSwingUp`,
:class:`~cartpole_mj.controllers.energy_pumping.ImplicitEnergyPumpingSwingUp`; the
:class:`~cartpole_mj.blocks.integrator.Integrator`; the
:class:`~cartpole_mj.blocks.estimator.StateObserver`. Not compiled: laws with a clock or state of
their own (``idle`` / ``reset``: the adaptive swing-up of the robust preset, the optimal law's
tracker), whose schemes run on the reference path.

Loading numba and the cached code costs a fresh process about 0.7 s of CPU, so by default a single
run uses the compiled period when it is long enough to pay for it or once it is loaded
(:func:`compiled_enabled`), and a batch always; ``compiled=True`` / ``CARTPOLE_MJ_COMPILED=1``
always, ``compiled=False`` / ``CARTPOLE_MJ_COMPILED=0`` never (the reference path).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

__all__ = ["GAINS", "STATE", "CompiledScheme", "compile_scheme", "compiled_enabled", "kernels",
           "pack_law", "pack_selector", "why_not_compiled"]

# block codes (0: none)
LAW_EXPLICIT_SWINGUP = 1
LAW_PIDPBC = 2
LAW_LQR = 3
LAW_IDAPBC = 4
LAW_IMPLICIT_SWINGUP = 5
LAW_PUMP = 6
LAW_PUMP_IMPLICIT = 7
SEL_THRESHOLD = 1
SEL_BASIN = 2
EST_OBSERVER = 1

GAINS = 24
"""Width of a packed constants row (the largest block, IDA-PBC, needs 19)."""
HISTORY = 128
STATE = 16 + 2 * HISTORY
"""Scheme state: ``[mode, v_bar, v_prev, has_estimate, est_theta, est_x_c, est_theta_dot,
est_x_c_dot]``, then the state of a law that has one (``[8:16]``, the adaptive target of
:class:`~cartpole_mj.compose.adaptive.AdaptiveSwingUp`) and its history (``HISTORY`` pairs)."""
LAW_ADAPTIVE_EXPLICIT = 8
LAW_ADAPTIVE_IMPLICIT = 9
# codes row: [swingup law, stabiliser law, selector, select (0/1), estimator, estimate_laws,
#             fixed mode used when select is 0 (-1: keep)]
CODES = 8
# limits row: [Ts, Ts/2, v_max, a_max]
LIMITS = 4


PAYBACK_PERIODS = 200_000
"""Control periods of a single run from which the compiled period pays for loading numba and
its cached machine code in a fresh process (about 0.7 s of CPU, against about 3 us saved per
period; docs/notes/compiled.md). Shorter work in a process that has not loaded it yet stays on the
reference path unless asked for."""


def compiled_enabled(periods: int | None = None, compiled: bool | None = None,
                     module: str = "cartpole_mj.blocks._kernels") -> bool:
    """Whether to use the compiled period for work of ``periods`` control periods (all runs together).

    ``compiled`` True / False decides; else ``CARTPOLE_MJ_COMPILED`` (``1`` on, ``0`` off); else
    (automatic) on when ``module`` (the compiled code) is already loaded in this process or when
    ``periods`` (None: unknown, counts as long) reaches :data:`PAYBACK_PERIODS`.
    """
    if compiled is not None:
        return bool(compiled)
    env = os.environ.get("CARTPOLE_MJ_COMPILED", "").strip().lower()
    if env in ("0", "false", "no", "off"):
        return False
    if env in ("1", "true", "yes", "on"):
        return True
    import sys

    return module in sys.modules or periods is None or periods >= PAYBACK_PERIODS


def _row(values: Any) -> np.ndarray:
    out = np.zeros(GAINS)
    vals = [float(v) for v in values]
    out[:len(vals)] = vals
    return out


def pack_law(law: Any, l_map: float) -> tuple[int, np.ndarray] | None:
    """``(code, constants)`` of a law with a compiled form, else None.

    ``l_map`` is the nominal length of the scheme's coordinate map (implicit laws); row[0] holds it.
    """
    from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp, ImplicitEnergyPumpingSwingUp
    from cartpole_mj.controllers.ida_pbc import IDAPBC
    from cartpole_mj.controllers.implicit_swingup import ImplicitSwingUp
    from cartpole_mj.controllers.lqr import LQR
    from cartpole_mj.controllers.pid_pbc import PIDPBC
    from cartpole_mj.controllers.swingup import ExplicitSwingUp

    hook = getattr(law, "compiled_form", None)
    if hook is not None:  # a block of a higher layer that declares its compiled form
        return hook(l_map)
    if getattr(law, "idle", None) is not None or getattr(law, "reset", None) is not None:
        return None
    t = type(law)
    try:
        if t is ExplicitSwingUp:
            return LAW_EXPLICIT_SWINGUP, _row((l_map, *law._k))
        if t is PIDPBC:
            return LAW_PIDPBC, _row((l_map, *law._k))
        if t is LQR:
            return LAW_LQR, _row((l_map, *law.K))
        if t is IDAPBC:
            return LAW_IDAPBC, _row((l_map, *law._c))
        if t is ImplicitSwingUp:
            gn, ph = law.gains, law.physical
            return LAW_IMPLICIT_SWINGUP, _row((l_map, ph.l, ph.g, gn.kc, gn.kE, gn.kx, gn.KV, gn.K_Delta,
                                               gn.ky, gn.Ebar_star, gn.d_min))
        if t is EnergyPumpingSwingUp or t is ImplicitEnergyPumpingSwingUp:
            gn, ph = law.gains, law.physical
            code = LAW_PUMP if t is EnergyPumpingSwingUp else LAW_PUMP_IMPLICIT
            return code, _row((l_map, ph.l, ph.g, gn.a_pump, gn.k_pump, gn.a_cart, gn.kx, gn.kd,
                               gn.E_target, gn.w_rest, gn.a_guard, gn.x_guard, gn.k_guard))
    except (TypeError, ValueError):  # stacked (array) fields: not a per-run law
        return None
    return None


def pack_selector(selector: Any) -> tuple[int, np.ndarray] | None:
    """``(code, constants)`` of a selector with a compiled form, else None."""
    from cartpole_mj.blocks.selector import BasinSelector, Selector

    try:
        if type(selector) is Selector:
            return SEL_THRESHOLD, _row(selector._k)
        if type(selector) is BasinSelector:
            return SEL_BASIN, _row((*selector._k, selector.c_enter, selector.c_exit, selector.theta_max,
                                    selector.theta_exit))
    except (TypeError, ValueError):
        return None
    return None


def pack_estimator(est: Any) -> tuple[int, np.ndarray] | None:
    """``(code, constants)`` of a state estimate with a compiled form (None: no estimate = code 0)."""
    from cartpole_mj.blocks.estimator import StateObserver

    if est is None:
        return 0, _row(())
    if type(est) is StateObserver:
        try:
            return EST_OBSERVER, _row((est.period, est.l, est.g, est.r1, est.alpha_theta, est.beta_theta,
                                       est.alpha_x, est.beta_x))
        except (TypeError, ValueError):
            return None
    return None


def why_not_compiled(scheme: Any) -> str | None:
    """None if ``scheme`` (one run) has a compiled form, else the block that has none."""
    if getattr(scheme, "_initial", None) is not None:
        return "a stacked scheme (use CompiledScheme.batch)"
    if scheme._idle is not None:
        return f"swing-up law {type(scheme.swingup).__name__} has a clock (idle)"
    for law, name in ((scheme.swingup, "swing-up"), (scheme.stabilizer, "stabiliser")):
        if pack_law(law, 1.0) is None:
            return f"{name} {type(law).__name__} has no compiled form"
    if pack_selector(scheme.selector) is None:
        return f"selector {type(scheme.selector).__name__} has no compiled form"
    if pack_estimator(scheme.estimator) is None:
        return f"estimator {type(scheme.estimator).__name__} has no compiled form"
    if not isinstance(scheme.integrator._vmax, float | int):
        return "per-run limits"
    return None


def _pack_one(scheme: Any, l_map: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """codes, constants (4, GAINS: swing-up, stabiliser, selector, estimator), limits of one run."""
    parts = [pack_law(scheme.swingup, l_map), pack_law(scheme.stabilizer, l_map),
             pack_selector(scheme.selector), pack_estimator(scheme.estimator)]
    if any(p is None for p in parts) or scheme._idle is not None:
        return None
    codes = np.zeros(CODES, dtype=np.int64)
    codes[0], codes[1], codes[2], codes[4] = (p[0] for p in parts)  # type: ignore[index]
    codes[3] = 1 if scheme._select is True else 0
    codes[5] = 1 if scheme.estimate_laws else 0
    gains = np.stack([p[1] for p in parts])  # type: ignore[index]
    integ = scheme.integrator
    limits = np.array([integ.period, integ._half, float(integ._vmax), float(integ._amax)])
    return codes, gains, limits


class CompiledScheme:
    """The packed form of one scheme (or of ``B`` schemes, a batch) and its state arrays.

    Build with :func:`compile_scheme` (one run) or :meth:`batch` (the runs of a stacked scheme).
    ``codes`` ``(B, CODES)``, ``gains`` ``(B, 4, GAINS)``, ``limits`` ``(B, LIMITS)``, ``state``
    ``(B, STATE)``; ``B = 1`` for one run.
    """

    def __init__(self, codes: np.ndarray, gains: np.ndarray, limits: np.ndarray) -> None:
        self.codes = np.ascontiguousarray(codes, dtype=np.int64)
        self.gains = np.ascontiguousarray(gains, dtype=float)
        self.limits = np.ascontiguousarray(limits, dtype=float)
        self.state = np.zeros((len(self.codes), STATE))
        self.batch_size = len(self.codes)

    @classmethod
    def batch(cls, schemes: list[Any], l_nominal: Any) -> CompiledScheme | None:
        """The compiled form of the runs of a stacked scheme (None if one has no compiled form)."""
        packs = []
        for sc, l in zip(schemes, l_nominal, strict=True):
            if why_not_compiled(sc) is not None:
                return None
            p = _pack_one(sc, float(l))
            if p is None:
                return None
            packs.append(p)
        return cls(np.stack([p[0] for p in packs]), np.stack([p[1] for p in packs]),
                   np.stack([p[2] for p in packs]))

    def load(self, scheme: Any) -> None:
        """Copy the scheme's state (mode, integrator, last ``v``, estimate) into :attr:`state`."""
        b = self.batch_size
        st = self.state
        st[:] = 0.0
        st[:, 0] = np.broadcast_to(np.asarray(scheme.mode, dtype=float), (b,))
        st[:, 1] = np.broadcast_to(np.asarray(scheme.integrator.v_bar, dtype=float), (b,))
        st[:, 2] = np.broadcast_to(np.asarray(scheme._v_prev, dtype=float), (b,))
        est = scheme.estimate
        if est is not None:
            st[:, 3] = 1.0
            for j in range(4):
                st[:, 4 + j] = np.broadcast_to(np.asarray(est[j], dtype=float), (b,))
        if b == 1:
            for law in (scheme.swingup, scheme.stabilizer):
                hook = getattr(law, "compiled_load", None)
                if hook is not None:
                    hook(st[0])

    def store(self, scheme: Any) -> None:
        """Copy :attr:`state` back into the scheme (floats for one run, arrays for a batch)."""
        from cartpole_mj.core.coords import ExplicitState

        st = self.state
        if self.batch_size == 1 and getattr(scheme, "_initial", None) is None:
            for law in (scheme.swingup, scheme.stabilizer):
                hook = getattr(law, "compiled_store", None)
                if hook is not None:
                    hook(st[0])
            scheme.mode = int(st[0, 0])
            scheme.integrator.v_bar = float(st[0, 1])
            if scheme.estimator is not None:
                scheme._v_prev = float(st[0, 2])
            scheme.estimate = ExplicitState(*(float(st[0, 4 + j]) for j in range(4))) if st[0, 3] else None
            return
        scheme.mode = st[:, 0].astype(np.int64)
        scheme.integrator.v_bar = st[:, 1].copy()
        if scheme.estimator is not None:
            scheme._v_prev = st[:, 2].copy()
            scheme.estimate = (ExplicitState(*(st[:, 4 + j].copy() for j in range(4))) if st[0, 3]
                               else None)

    def step_batch(self, x: Any, x_c_ref: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One period of every run: ``(v, v_bar_command, mode, status)`` as new ``(B,)`` arrays."""
        b = self.batch_size
        cols = [_column(c, b) for c in x]
        out = np.empty((4, b))
        kernels().batch_period(self.codes, self.gains, self.limits, self.state, cols[0], cols[1],
                               cols[2], cols[3], _column(x_c_ref, b), out)
        return out[0], out[1], out[2].astype(np.int64), out[3].astype(np.int64)


def _column(c: Any, b: int) -> np.ndarray:
    """``c`` as a contiguous float64 ``(b,)`` array (the plant's columns already are: no copy)."""
    if type(c) is np.ndarray and c.dtype == np.float64 and c.shape == (b,) and c.flags.c_contiguous:
        return c
    return np.ascontiguousarray(np.broadcast_to(np.asarray(c, dtype=float), (b,)))


def compile_scheme(scheme: Any, l_map: float | None = None) -> CompiledScheme | None:
    """The compiled form of a one-run scheme, or None (:func:`why_not_compiled` says why)."""
    if why_not_compiled(scheme) is not None:
        return None
    if l_map is None:
        l_map = _map_length(scheme)
    p = _pack_one(scheme, l_map)
    if p is None:
        return None
    return CompiledScheme(p[0][None, :], p[1][None, :, :], p[2][None, :])


def _map_length(scheme: Any) -> float:
    """The nominal ``l`` of the scheme's implicit coordinate map (any value if it has none)."""
    for cmap in scheme._maps:
        if cmap is not None:
            return float(cmap.keywords["l"])
    return 1.0


_KERNELS: Any = None


def kernels() -> Any:
    """The compiled kernels (numba imported and the cached machine code loaded on first use)."""
    global _KERNELS
    if _KERNELS is None:
        from cartpole_mj.blocks import _kernels

        _KERNELS = _kernels
    return _KERNELS


def warm_up() -> float:
    """Compile (or load from the cache) every kernel now; returns the seconds it took."""
    import time

    t0 = time.perf_counter()
    k = kernels()
    codes = np.zeros((1, CODES), dtype=np.int64)
    codes[0, :3] = (LAW_EXPLICIT_SWINGUP, LAW_PIDPBC, SEL_THRESHOLD)
    gains = np.zeros((1, 4, GAINS))
    limits = np.array([[1e-3, 5e-4, 1.0, 1.0]])
    state = np.zeros((1, STATE))
    one = np.zeros(1)
    k.batch_period(codes, gains, limits, state, one, one, one, one, one, np.empty((4, 1)))
    return time.perf_counter() - t0


_TWO_PI = 2.0 * math.pi
