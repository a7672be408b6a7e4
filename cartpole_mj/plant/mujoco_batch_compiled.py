"""The compiled control period of a whole batch inside :class:`mujoco.batch.Batch`'s own stepping.

The batch engine's Python loop (:func:`cartpole_mj.simulation.loop.run_loop` on a
:class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant`) calls ``Batch.step(nstep=substeps)`` once
per period: the batch then loads each simulation's state row, steps it once and saves it back, and
that per-call work makes ``Batch.step`` alone cost ~1.3-1.5x ``mj_step``. Here, as for one run
(:mod:`cartpole_mj.plant.mujoco_compiled`), the period of
:func:`cartpole_mj.blocks._kernels.period` runs as MuJoCo's control callback (``mjcb_control``, a
numba ``cfunc``), so that one ``Batch.step(nstep=K * substeps)`` runs ``K`` periods of every run:
at the first physics step of each period the callback reads the run's ``qpos`` / ``qvel`` (the
measurement at ``t_k``), records the force of the previous period, evaluates selector -> law ->
integrator (the batch path's non-strict period, :func:`~cartpole_mj.blocks._kernels.batch_period`),
writes ``ctrl = v_bar`` and writes the row straight into the columns ``(11, B, n + 1)`` of the run
(no per-period Python work, no recorder, no copies per run afterwards).

Which run a callback serves: the batch's model carries one ``userdata`` slot holding the run's index
(``userdata`` is part of the state row, so each simulation keeps its own); the callback acts only on
the batch's own ``mjModel`` / ``mjData`` (their addresses are found by one probing ``forward`` of run
0, which recomputes what the plant's reset computed) and under the lock of the one-run driver. Only
``nthread = 1`` (the sweep's setting).

The rows are those of the Python loop bit for bit (the same physics, the same kernel, the same
floats), except where MuJoCo itself intervenes in a way the loop sees one period earlier: a run whose
state MuJoCo reset (its bad-state warnings) or in which MuJoCo raised is not taken from here;
:func:`run_compiled_batch` names those runs and the caller runs them again on the Python loop
(:func:`cartpole_mj.compose.simulate.simulate_batch`; runs are independent, so a run computed in a
smaller batch has the same rows).
"""

from __future__ import annotations

import ctypes
import math
import mmap
from typing import Any

import llvmlite.binding as _llb
import mujoco
import numba
import numpy as np
from mujoco.batch import SimulationError
from numba import types

from cartpole_mj.blocks._kernels import period as _period
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.plant.mujoco_compiled import _LOCK, _addr, _f64, _i64, context_reader
from cartpole_mj.plant.mujoco_plant import BAD_STATE_WARNINGS

__all__ = ["CHUNK", "batch_compiled_reason", "chunk_periods", "run_compiled_batch"]

CHUNK = 1 << 18
"""Env-steps (periods x runs) per ``Batch.step`` call, about half a second: between two calls stop
signals are taken (:func:`chunk_periods`)."""


def chunk_periods(batch_size: int) -> int:
    """Periods per ``Batch.step`` call for ``batch_size`` runs (32-1024: a call loads and saves each
    run's state row once, so a few dozen periods per call already make that cost negligible)."""
    return max(32, min(1024, CHUNK // max(1, batch_size)))

_SYMBOL = "cartpole_mj_batch_control_context"
_CELL = np.zeros(1, dtype=np.int64)  # address of the current context array (0: none)
_llb.add_symbol(_SYMBOL, _CELL.ctypes.data)
_NCOLS = 11  # simulation.trajectory.RECORDED
_NUMBER = 1  # Batch.warning[sim, warning] holds (lastinfo, number)

# context layout (int64)
_M, _D, _OQPOS, _OQVEL, _OCTRL, _OFORCE, _OUSER, _B, _N1, _DATA = range(10)
_SUBS, _KS, _K0, _SUBSTEPS, _CODES, _GAINS, _LIMITS, _STATE, _TIMES, _VALUES = range(10, 20)
_NREF, _R, _SCRATCH, _TS = range(20, 24)
_NCTX = 24


_context = context_reader(_SYMBOL)


@numba.cfunc(types.void(types.voidptr, types.voidptr), cache=True, error_model="numpy")
def _control(m, d):  # type: ignore[no-untyped-def]  # pragma: no cover - runs inside Batch.step
    c = _context()
    if c == 0:
        return
    ip = numba.carray(_i64(c), (_NCTX,))
    base = _addr(d)
    if base != ip[_D] or _addr(m) != ip[_M]:
        return
    nb = ip[_B]
    sim = int(numba.carray(_f64(numba.carray(_i64(base + ip[_OUSER]), (1,))[0]), (1,))[0])
    if sim < 0 or sim >= nb:
        return
    subs = numba.carray(_i64(ip[_SUBS]), (nb,))
    sub = subs[sim]
    if sub == 0:
        ks = numba.carray(_i64(ip[_KS]), (nb,))
        k = ks[sim]
        n1 = ip[_N1]
        if k >= n1 - 1:
            return
        data = numba.carray(_f64(ip[_DATA]), (_NCOLS, nb, n1))
        if k > ip[_K0]:  # the force held over the previous period (this call's, so this run's)
            data[7, sim, k - 1] = numba.carray(_f64(numba.carray(_i64(base + ip[_OFORCE]), (1,))[0]), (1,))[0]
        qpos = numba.carray(_f64(numba.carray(_i64(base + ip[_OQPOS]), (1,))[0]), (2,))
        qvel = numba.carray(_f64(numba.carray(_i64(base + ip[_OQVEL]), (1,))[0]), (2,))
        x_c, theta, x_c_dot, theta_dot = qpos[0], qpos[1], qvel[0], qvel[1]
        t = k * numba.carray(_f64(ip[_TS]), (1,))[0]  # k * Ts, as MuJoCoBatchPlant stamps it
        r = ip[_R]
        nref = numba.carray(_i64(ip[_NREF]), (nb,))[sim]
        values = numba.carray(_f64(ip[_VALUES]), (nb, r))
        j = 0
        if nref > 1:  # values[max(0, bisect_right(times, t) - 1)], as Schedule.__call__
            times = numba.carray(_f64(ip[_TIMES]), (nb, r))
            while j + 1 < nref and times[sim, j + 1] <= t:
                j += 1
        ref = values[sim, j]
        codes = numba.carray(_i64(ip[_CODES]), (nb, 8))
        gains = numba.carray(_f64(ip[_GAINS]), (nb, 4, 24))
        lim = numba.carray(_f64(ip[_LIMITS]), (nb, 4))
        state = numba.carray(_f64(ip[_STATE]), (nb, 16 + 2 * 128))
        out = numba.carray(_f64(ip[_SCRATCH]), (nb, 4))[sim]
        _period(codes[sim], gains[sim], lim[sim], state[sim], theta, x_c, theta_dot, x_c_dot, ref, out,
                False)
        numba.carray(_f64(numba.carray(_i64(base + ip[_OCTRL]), (1,))[0]), (1,))[0] = out[1]
        data[0, sim, k] = t
        data[1, sim, k] = theta
        data[2, sim, k] = x_c
        data[3, sim, k] = theta_dot
        data[4, sim, k] = x_c_dot
        data[5, sim, k] = out[0]
        data[6, sim, k] = out[1]
        data[7, sim, k] = math.nan
        data[8, sim, k] = out[2]
        data[9, sim, k] = out[3]
        data[10, sim, k] = ref
        ks[sim] = k + 1
    sub += 1
    if sub == ip[_SUBSTEPS]:
        sub = 0
    subs[sim] = sub


@numba.cfunc(types.void(types.voidptr, types.voidptr), cache=True)
def _probe(m, d):  # type: ignore[no-untyped-def]  # pragma: no cover - runs inside Batch.forward
    c = _context()
    if c == 0:
        return
    ip = numba.carray(_i64(c), (2,))
    ip[0] = _addr(m)
    ip[1] = _addr(d)


def _rows_buffer(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialised float64 array of ``shape`` for the batch's rows, in fresh anonymous memory
    *without* transparent huge pages (``MADV_NOHUGEPAGE``; numpy asks for huge pages on arrays of
    4 MB and more). Measured on this project's VM: the first touch of 225 MB took 0.03-0.93 s of CPU
    with huge pages (the kernel zeroes, and compacts memory for, each 2-MB page at its first touch)
    against 0.10-0.13 s without, and the rows are written once, period by period
    (``experiments/bench_batch_memory.py``). The array is a view of the mapping, which lives as long
    as any view of it (the per-run columns). Where the platform has no ``mmap`` advice: ``np.empty``."""
    nbytes = int(np.prod(shape)) * 8
    advice = getattr(mmap, "MADV_NOHUGEPAGE", None)
    if nbytes < (4 << 20) or advice is None or not hasattr(mmap, "MAP_ANONYMOUS"):
        return np.empty(shape)
    try:
        buf = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
        buf.madvise(advice)
    except (OSError, ValueError):  # pragma: no cover - a platform without the advice
        return np.empty(shape)
    return np.frombuffer(buf, dtype=np.float64).reshape(shape)


_OFFSETS: dict[str, int] = {}


def _pointer_offsets(model: mujoco.MjModel) -> dict[str, int] | None:
    """Byte offsets of the ``qpos``, ``qvel``, ``ctrl``, ``actuator_force``, ``userdata`` pointers in
    the ``mjData`` struct, found once per process by looking for their values in an ``mjData`` of
    ``model`` (no header parsing); None if one is not found."""
    if _OFFSETS:
        return _OFFSETS
    d = mujoco.MjData(model)
    want = {name: getattr(d, name).ctypes.data for name in ("qpos", "qvel", "ctrl", "actuator_force",
                                                             "userdata")}
    if len(set(want.values())) != len(want):  # an empty array shares its address: not identifiable
        return None
    found: dict[str, int] = {}
    page = 4096
    for start in range(0, 1 << 21, page):  # the pointers lie inside the struct, after its fixed arrays
        raw = (ctypes.c_int64 * (page // 8)).from_address(d._address + start)
        window = np.frombuffer(raw, dtype=np.int64)
        for name, value in want.items():
            if name not in found:
                hit = np.flatnonzero(window == value)
                if hit.size:
                    found[name] = start + 8 * int(hit[0])
        if len(found) == len(want):
            _OFFSETS.update(found)
            return _OFFSETS
    return None  # pragma: no cover - an mjData layout we cannot read


def batch_compiled_reason(plant: Any, scheme: Any, nthread: int) -> str | None:
    """Why the batch of ``plant`` / ``scheme`` cannot run through the callback (None: it can)."""
    from cartpole_mj.plant.mujoco_batch import MuJoCoBatchPlant

    if type(plant) is not MuJoCoBatchPlant:
        return "the plant is wrapped (sensors, delay or kick) or not a MuJoCo batch"
    if plant._key != ("p", 0, 0):
        return "PI inner loop or MuJoCo delays"
    if nthread != 1:
        return "more than one batch thread"
    b = plant.batch
    if b.model.nu != 1 or b.model.nuserdata < 1:
        return "model without the run-index slot"
    if b.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:
        return "RK4 calls the controller four times a step"
    if getattr(scheme, "_compiled", None) is None:
        return "a block of the scheme has no compiled form"
    return None


def run_compiled_batch(plant: Any, scheme: Any, x0: ExplicitState, duration: float, reference: Any
                       ) -> tuple[np.ndarray, list[int]] | None:
    """Run ``scheme`` (stacked, compiled) on the batch ``plant`` from ``x0`` for ``duration``.

    Returns the recorded columns as one ``(11, B, n + 1)`` array (:data:`RECORDED` order, the final
    row's command columns NaN, as :func:`~cartpole_mj.simulation.loop.run_loop` records them) and the
    runs that must be run again on the Python loop (MuJoCo reset their state or raised), or None if
    the callback could not serve the batch (then nothing is valid: run it on the Python loop). The
    scheme's and the plant's state are left as the Python loop leaves them (final mode, largest
    ``|x_c|``).
    """
    from cartpole_mj.core.stopsignals import deferred, pending_signals, take_stop

    b = plant.batch
    nb = plant.batch_size
    ts = plant.control_period
    n = round(duration / ts)
    offsets = _pointer_offsets(b.model)
    if offsets is None:  # pragma: no cover
        return None
    plant.reset(x0)
    scheme.reset(x0.x_c_dot)
    cs = scheme._compiled
    ud = b.bind("userdata")
    ud[:, 0] = np.arange(nb, dtype=float)
    probe = np.zeros(2, dtype=np.int64)
    with _LOCK:
        prev = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(_probe.ctypes)
        _CELL[0] = probe.ctypes.data
        try:
            b.forward(ids=[0])  # the state is unchanged: run 0's derived fields computed again, alike
        finally:
            _CELL[0] = 0
            mujoco.set_mjcb_control(prev)
    if not (probe[0] and probe[1]):  # pragma: no cover
        return None
    data = _rows_buffer((_NCOLS, nb, n + 1))
    subs = np.zeros(nb, dtype=np.int64)
    ks = np.zeros(nb, dtype=np.int64)
    schedules = getattr(reference, "schedules", None) or [reference] * nb
    r = max(len(s.times) for s in schedules)
    times = np.zeros((nb, r))
    values = np.zeros((nb, r))
    nref = np.zeros(nb, dtype=np.int64)
    for i, s in enumerate(schedules):
        nref[i] = len(s.times)
        times[i, :nref[i]] = s.times
        values[i, :nref[i]] = s.values
    scratch = np.zeros((nb, 4))
    tsa = np.array([ts])
    ip = np.zeros(_NCTX, dtype=np.int64)
    ip[_M], ip[_D] = probe
    ip[_OQPOS], ip[_OQVEL], ip[_OCTRL] = offsets["qpos"], offsets["qvel"], offsets["ctrl"]
    ip[_OFORCE], ip[_OUSER] = offsets["actuator_force"], offsets["userdata"]
    ip[_B], ip[_N1], ip[_DATA] = nb, n + 1, data.ctypes.data
    ip[_SUBS], ip[_KS], ip[_SUBSTEPS] = subs.ctypes.data, ks.ctypes.data, plant.substeps
    ip[_CODES], ip[_GAINS] = cs.codes.ctypes.data, cs.gains.ctypes.data
    ip[_LIMITS], ip[_STATE] = cs.limits.ctypes.data, cs.state.ctypes.data
    ip[_TIMES], ip[_VALUES], ip[_NREF], ip[_R] = times.ctypes.data, values.ctypes.data, nref.ctypes.data, r
    ip[_SCRATCH], ip[_TS] = scratch.ctypes.data, tsa.ctypes.data
    keep = (data, subs, ks, times, values, nref, scratch, tsa, cs)  # alive while the callback runs
    force = b.bind("actuator_force")
    failed: set[int] = set()
    ids: np.ndarray | None = None
    sig_pending = pending_signals()
    k = 0
    with deferred():
        while k < n:
            if sig_pending:
                raise take_stop()
            step = min(chunk_periods(nb), n - k)
            ip[_K0] = k
            with _LOCK:
                prev = mujoco.get_mjcb_control()
                mujoco.set_mjcb_control(_control.ctypes)
                _CELL[0] = ip.ctypes.data
                try:
                    b.step(ids=ids, nstep=step * plant.substeps)
                except SimulationError as exc:  # those runs go to the Python loop; the rest go on
                    failed.update(np.asarray(exc.ids).tolist())
                    ids = np.array(sorted(set(range(nb)) - failed), dtype=np.int64)
                finally:
                    _CELL[0] = 0
                    mujoco.set_mjcb_control(prev)
            k += step
            data[7, :, k - 1] = force[:, 0]  # the force held over the chunk's last period
            if ids is not None and not ids.size:
                break
    del keep
    alive = np.array([i not in failed for i in range(nb)])
    if not (ks[alive] == n).all():  # the callback did not serve every period: nothing is valid
        return None
    w = b.warning
    for code in BAD_STATE_WARNINGS.values():
        failed.update(np.flatnonzero(w[:, int(code), _NUMBER] > 0).tolist())
    # the final measurement (its command columns NaN), as run_loop's final row
    q, v = b.bind("qpos"), b.bind("qvel")
    data[0, :, n] = n * ts
    data[1, :, n], data[2, :, n] = q[:, 1], q[:, 0]
    data[3, :, n], data[4, :, n] = v[:, 1], v[:, 0]
    data[5:8, :, n] = math.nan
    data[8, :, n] = cs.state[:, 0]
    data[9, :, n] = 0.0
    data[10, :, n] = reference(data[0, :, n]) if len(reference.times) != 1 else reference.values[0]
    cs.store(scheme)
    plant._k = n
    # the plant's largest |x_c| over every measurement (NaN sticky), as MuJoCoBatchPlant._measure keeps it
    np.maximum(plant._extreme, np.max(np.abs(data[2]), axis=1), out=plant._extreme)
    return data, sorted(failed)

