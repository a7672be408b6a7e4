"""The compiled control period inside MuJoCo's own stepping: ``mj_step(m, d, nstep=K)`` runs ``K`` periods.

For one run on a plain :class:`~cartpole_mj.plant.mujoco_plant.MuJoCoPlant` (velocity loop without
PI, no delays: the plant whose step is ``ctrl = v_bar; mj_step``) the per-period Python work of the
loop (the scheme, the plant's step, the recorder) costs more than MuJoCo's physics. Here the period
of :func:`cartpole_mj.blocks._kernels.period` runs as MuJoCo's control callback (``mjcb_control``,
a numba ``cfunc``): at the first physics step of each period it reads ``qpos`` / ``qvel`` (the
measurement at ``t_k``, exactly what the plant's step returned after the previous period), records
the force of the previous period, evaluates selector -> law -> integrator, writes ``ctrl = v_bar``
(MuJoCo reads ``ctrl`` only in the actuation stage that follows the callback, so this is the
command the Python loop would have set before ``mj_step``) and writes the row into a preallocated
buffer. :class:`CallbackDriver` steps in chunks (at most ``progress_every`` periods and one recorder
block): between chunks it hands the rows to the recorder, reports progress and takes stop signals.

The callback is process-global. The driver installs it only while its ``mj_step`` runs, under a
lock (two compiled runs in two threads take turns chunk by chunk), restores the previous callback
after each chunk, and the callback acts only on the ``mjData`` of the run (its address is checked):
a batch (:mod:`mujoco.batch`) or another model stepped meanwhile in another thread is not touched,
but it does not see its own callback during a chunk either (no code of this package sets one).

MuJoCo checks the state at the start of each ``mj_step`` and resets a bad one (NaN, huge values),
after the Python loop has already measured it: the callback watches MuJoCo's warning counters
(``mjData.warning``, located once per process) and hands such a period to the Python loop in the
same way. Where the reference would raise (an infinite angle) the callback stops acting; the driver restores
the state saved at the start of the chunk (``mj_getState``, ``mjSTATE_INTEGRATION``), replays the
chunk up to that period and hands it to the Python loop, which then raises as it always did (the
rows, the progress reports, the warning counters and the state are those of the reference).

The cfunc finds its context through one external symbol (a cell holding the address of the current
context array, registered with ``llvmlite.binding.add_symbol``), so nothing run-specific is compiled
in and ``cache=True`` keeps the machine code on disk between processes.
"""

from __future__ import annotations

import ctypes
import math
import threading
from collections.abc import Callable
from typing import Any

import llvmlite.binding as _llb
import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from cartpole_mj.blocks._kernels import period as _period
from cartpole_mj.blocks.compiled import STATE as _STATE_SIZE
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.plant.base import Measurement
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant

__all__ = ["CallbackDriver", "driver_for"]

_SYMBOL = "cartpole_mj_control_context"
_CELL = np.zeros(1, dtype=np.int64)  # address of the current context array (0: none)
_llb.add_symbol(_SYMBOL, _CELL.ctypes.data)
_LOCK = threading.Lock()
_NCOLS = 11  # simulation.trajectory.RECORDED

# context layout (int64)
_D, _QPOS, _QVEL, _CTRL, _FORCE, _CODES, _GAINS, _LIMITS, _STATE, _ROWS = range(10)
_CAP, _I, _SUB, _SUBSTEPS, _K, _BAIL, _TIMES, _VALUES, _NREF, _FP = range(10, 20)
_WARN, _WSNAP, _NWARN, _TAKEN = range(20, 24)
_NCTX = 24


def context_reader(symbol: str) -> Any:
    """A numba intrinsic that loads the int64 at the process symbol ``symbol`` (registered with
    ``llvmlite.binding.add_symbol``): the address of the current context array, read by a ``cfunc``
    that MuJoCo calls and that therefore takes no argument of ours."""

    @intrinsic
    def read(typingctx):  # type: ignore[no-untyped-def]
        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            gv = builder.module.globals.get(symbol)
            if gv is None:
                gv = ir.GlobalVariable(builder.module, ir.IntType(64), symbol)
                gv.linkage = "external"
            return builder.load(gv)
        return types.int64(), codegen

    return read


_context = context_reader(_SYMBOL)


@intrinsic
def _f64(typingctx, addr):  # type: ignore[no-untyped-def]
    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], ir.PointerType(ir.DoubleType()))
    return types.CPointer(types.float64)(types.int64), codegen


@intrinsic
def _i64(typingctx, addr):  # type: ignore[no-untyped-def]
    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], ir.PointerType(ir.IntType(64)))
    return types.CPointer(types.int64)(types.int64), codegen


@intrinsic
def _addr(typingctx, ptr):  # type: ignore[no-untyped-def]
    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.ptrtoint(args[0], ir.IntType(64))
    return types.int64(types.voidptr), codegen


@numba.cfunc(types.void(types.voidptr, types.voidptr), cache=True, error_model="numpy")
def _control(m, d):  # type: ignore[no-untyped-def]  # pragma: no cover - runs inside mj_step
    c = _context()
    if c == 0:
        return
    ip = numba.carray(_i64(c), (_NCTX,))
    if _addr(d) != ip[_D] or ip[_BAIL] != 0:
        return
    sub = ip[_SUB]
    # MuJoCo raised a warning (a bad state it reset, checked before this forward): the reference
    # takes this period over, from the state the plant's step would have returned
    nw = ip[_NWARN]
    warn = numba.carray(_i64(ip[_WARN]), (nw,))
    snap = numba.carray(_i64(ip[_WSNAP]), (nw,))
    for w in range(nw):
        if warn[w] != snap[w]:
            ip[_BAIL] = 1
            ip[_TAKEN] = ip[_I] if sub == 0 else ip[_I] - 1
            return
    if sub == 0:
        i = ip[_I]
        cap = ip[_CAP]
        rows = numba.carray(_f64(ip[_ROWS]), (cap, _NCOLS))
        if i > 0:  # the force held over the previous period
            rows[i - 1, 7] = numba.carray(_f64(ip[_FORCE]), (1,))[0]
        if i >= cap:
            ip[_BAIL] = 2
            return
        qpos = numba.carray(_f64(ip[_QPOS]), (2,))
        qvel = numba.carray(_f64(ip[_QVEL]), (2,))
        x_c, theta, x_c_dot, theta_dot = qpos[0], qpos[1], qvel[0], qvel[1]
        fp = numba.carray(_f64(ip[_FP]), (8,))
        lim = numba.carray(_f64(ip[_LIMITS]), (4,))
        k = ip[_K]
        t = k * fp[1]  # k * the plant's period, as MuJoCoPlant.step stamps the measurement
        nref = ip[_NREF]
        values = numba.carray(_f64(ip[_VALUES]), (nref,))
        j = 0
        if nref > 1:  # values[max(0, bisect_right(times, t) - 1)]
            times = numba.carray(_f64(ip[_TIMES]), (nref,))
            while j + 1 < nref and times[j + 1] <= t:
                j += 1
        ref = values[j]
        ext = fp[0]  # the plant's largest |x_c| (NaN sticky), as MuJoCoPlant.step keeps it
        if not abs(x_c) <= ext:
            fp[0] = abs(x_c) if (x_c == x_c and ext == ext) else math.nan
        codes = numba.carray(_i64(ip[_CODES]), (8,))
        gains = numba.carray(_f64(ip[_GAINS]), (4, 24))
        state = numba.carray(_f64(ip[_STATE]), (_STATE_SIZE,))
        out = fp[4:8]
        if _period(codes, gains, lim, state, theta, x_c, theta_dot, x_c_dot, ref, out, True):
            ip[_BAIL] = 1
            ip[_TAKEN] = i
            return
        numba.carray(_f64(ip[_CTRL]), (1,))[0] = out[1]
        r = rows[i]
        r[0], r[1], r[2], r[3], r[4] = t, theta, x_c, theta_dot, x_c_dot
        r[5], r[6], r[7], r[8], r[9], r[10] = out[0], out[1], math.nan, out[2], out[3], ref
        ip[_I] = i + 1
        ip[_K] = k + 1
    sub += 1
    if sub == ip[_SUBSTEPS]:
        sub = 0
    ip[_SUB] = sub


_WARN_OFFSET: list[int | None] = []


def _warning_offset(d: mujoco.MjData) -> int | None:
    """Byte offset of ``mjData.warning`` (the counters MuJoCo bumps when it resets a bad state) in
    the ``mjData`` struct, found once per process by writing a pattern through the bindings and
    looking for it (no header parsing); None if not found."""
    if _WARN_OFFSET:
        return _WARN_OFFSET[0]
    n = len(d.warning)
    saved = [(w.lastinfo, w.number) for w in d.warning]
    found = None
    try:
        for i, w in enumerate(d.warning):
            w.lastinfo, w.number = 0x3C3C0000 + i, 0x5A5A0000 + i
        pattern = np.array([v for i in range(n) for v in (0x3C3C0000 + i, 0x5A5A0000 + i)], dtype=np.int32)
        page = 4096
        for start in range(0, 1 << 21, page):  # the array lies inside the struct: pages before it are too
            window = np.frombuffer((ctypes.c_int32 * (page // 4 + 2 * n)).from_address(d._address + start),
                                   dtype=np.int32)
            for j in np.flatnonzero(window[:page // 4] == pattern[0]).tolist():
                if np.array_equal(window[j:j + 2 * n], pattern):
                    found = start + 4 * j
                    break
            if found is not None:
                break
    finally:
        for w, (info, num) in zip(d.warning, saved, strict=True):
            w.lastinfo, w.number = info, num
    _WARN_OFFSET.append(found)
    return found


def driver_for(plant: Any, scheme: Any) -> CallbackDriver | None:
    """A driver if ``plant`` is a plain :class:`MuJoCoPlant` and ``scheme`` has a compiled form."""
    if type(plant) is not MuJoCoPlant or not plant._plain or plant.model.nu != 1:
        return None
    if _warning_offset(plant.data) is None:  # pragma: no cover - an mjData layout we cannot read
        return None
    from cartpole_mj.blocks.compiled import compile_scheme

    compiled = compile_scheme(scheme)
    return None if compiled is None else CallbackDriver(plant, scheme, compiled)


class CallbackDriver:
    """Runs periods of one scheme on one plain MuJoCo plant through the control callback."""

    def __init__(self, plant: MuJoCoPlant, scheme: Any, compiled: Any) -> None:
        self.plant, self.scheme, self.compiled = plant, scheme, compiled
        self.fp = np.zeros(8)
        self.ctx = np.zeros(_NCTX, dtype=np.int64)
        self._rows = np.empty((0, _NCOLS))
        self._saved = np.empty(mujoco.mj_stateSize(plant.model, mujoco.mjtState.mjSTATE_INTEGRATION))
        nw = len(plant.data.warning)  # (lastinfo, number) int32 pairs, read as one int64 each
        addr = plant.data._address + _warning_offset(plant.data)  # type: ignore[operator]
        self._warn = np.frombuffer((ctypes.c_int64 * nw).from_address(addr), dtype=np.int64)
        self._warn_saved = np.empty(nw, dtype=np.int64)
        self._keep = plant.data  # the warning view points into it

    def run(self, k: int, n: int, reference: Any, recorder: Any, progress: Callable[[int, int], None] | None,
            progress_every: int, pending: Any) -> tuple[int, Measurement]:
        """Run periods ``k .. n - 1`` (fewer if a stop signal is pending or the reference must take a
        period over); returns the next period and the measurement at it. The scheme's and the
        plant's state are left as the Python loop would have left them."""
        plant, cs = self.plant, self.compiled
        m, d = plant.model, plant.data
        cs.load(self.scheme)
        cap = max(1, min(int(recorder.chunk), 16384))
        if self._rows.shape[0] != cap:
            self._rows = np.empty((cap, _NCOLS))
        rows = self._rows
        times = np.ascontiguousarray(reference.times, dtype=float)
        values = np.ascontiguousarray(reference.values, dtype=float)
        fp = self.fp
        fp[0] = plant._extreme
        fp[1] = plant.control_period
        ip = self.ctx
        ip[:] = 0
        ip[_D] = d._address
        ip[_QPOS], ip[_QVEL] = d.qpos.ctypes.data, d.qvel.ctypes.data
        ip[_CTRL], ip[_FORCE] = d.ctrl.ctypes.data, plant._force.ctypes.data
        ip[_CODES], ip[_GAINS] = cs.codes.ctypes.data, cs.gains.ctypes.data
        ip[_LIMITS], ip[_STATE] = cs.limits.ctypes.data, cs.state.ctypes.data
        ip[_TIMES], ip[_VALUES], ip[_NREF] = times.ctypes.data, values.ctypes.data, len(values)
        ip[_FP] = fp.ctypes.data
        ip[_WARN], ip[_WSNAP], ip[_NWARN] = (self._warn.__array_interface__["data"][0],
                                             self._warn_saved.ctypes.data, len(self._warn))
        ip[_SUBSTEPS] = plant.substeps
        every = progress_every if progress is not None and progress_every > 0 else cap
        used = 0  # rows of the buffer filled
        saved_state = np.empty_like(cs.state)
        stopped = False
        try:
            while k < n and not stopped:
                if pending:
                    break
                step = min(n - k, cap - used, every - k % every)
                # state at the chunk's start: the chunk is replayed from here if the reference must
                # take over in its middle
                mujoco.mj_getState(m, d, self._saved, mujoco.mjtState.mjSTATE_INTEGRATION)
                saved_state[:] = cs.state
                self._warn_saved[:] = self._warn
                ext0 = fp[0]
                done = self._chunk(k, step, rows, used)
                if ip[_BAIL] == 1:
                    taken = int(ip[_TAKEN])
                    mujoco.mj_setState(m, d, self._saved, mujoco.mjtState.mjSTATE_INTEGRATION)
                    self._warn[:] = self._warn_saved
                    cs.state[:] = saved_state
                    fp[0] = ext0
                    done = self._chunk(k, taken, rows, used) if taken else 0
                    stopped = True
                if done:
                    rows[used + done - 1, 7] = float(plant._force[0])
                used += done
                k += done
                plant._k = k
                if used == cap:
                    recorder.extend(rows.copy())
                    used = 0
                if progress is not None and done and k % every == 0:
                    progress(k, n)
        finally:
            if used:
                recorder.extend(rows[:used].copy())
            cs.store(self.scheme)
            plant._extreme = float(fp[0])
        x_c, theta = d.qpos.tolist()
        x_c_dot, theta_dot = d.qvel.tolist()
        if not abs(x_c) <= plant._extreme:
            plant._extreme = abs(x_c) if x_c == x_c and plant._extreme == plant._extreme else math.nan
        meas = Measurement(k * plant.control_period, ExplicitState(theta, x_c, theta_dot, x_c_dot),
                           plant._force.item(0))
        return k, meas

    def _chunk(self, k: int, periods: int, rows: np.ndarray, used: int) -> int:
        """``mj_step`` over ``periods`` periods with the callback; returns the periods recorded."""
        ip = self.ctx
        ip[_ROWS] = rows.ctypes.data + used * _NCOLS * 8
        ip[_CAP] = rows.shape[0] - used
        ip[_I], ip[_SUB], ip[_K], ip[_BAIL] = 0, 0, k, 0
        plant = self.plant
        with _LOCK:
            prev = mujoco.get_mjcb_control()
            mujoco.set_mjcb_control(_control.ctypes)
            _CELL[0] = ip.ctypes.data
            try:
                mujoco.mj_step(plant.model, plant.data, nstep=periods * plant.substeps)
            finally:
                _CELL[0] = 0
                mujoco.set_mjcb_control(prev)
        return int(ip[_I])
