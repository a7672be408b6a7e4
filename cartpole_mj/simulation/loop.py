"""The one control loop that serves every plant (MuJoCo, the SNF reference, the rig emulator, the rig).

Per control period ``k``: read the measurement, evaluate the scheme (selector -> law -> integrator),
hold ``v_bar`` at the plant for one period, record the row. The plant decides what "one period" is
(a MuJoCo step, an RK4 step, or waiting for the rig's next packet).

With a :class:`~cartpole_mj.blocks.safety.SafetyEnvelope` the same loop checks every measurement and every
command; a violation, an exception of the controller or the plant, a
:class:`~cartpole_mj.blocks.safety.PlantFault` or Ctrl-C ends in a controlled stop: ``v_bar`` ramps to 0 at
the deceleration limit, is held, and the plant is disabled. While nothing trips, the commands are
exactly those of the loop without the envelope. A plant that can be disabled (the rig adapter) is
also ramped down at the normal end of a run if the last command still moves the cart.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from cartpole_mj.blocks.safety import ARMED, STATUS_SAFETY_STOP, PlantFault, SafetyEnvelope, SafetyError
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.reference import Schedule
from cartpole_mj.core.stopsignals import (
    deferred,
    interruptible,
    pending_signals,
    signal_name,
    stop_reason,
    take_pending,
    take_stop,
)
from cartpole_mj.plant.base import Measurement, Plant
from cartpole_mj.simulation.trajectory import Recorder

__all__ = ["run_loop"]


def run_loop(plant: Plant, scheme: ControlScheme, x0: ExplicitState, duration: float,
             reference: Schedule, recorder: Recorder | None = None,
             progress: Callable[[int, int], None] | None = None,
             progress_every: int = 1000, safety: SafetyEnvelope | None = None,
             compiled: bool | None = None) -> Recorder:
    """Run ``scheme`` on ``plant`` from ``x0`` for ``duration`` seconds.

    The same loop runs one plant on floats and a batch plant
    (:class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant`) with a stacked scheme
    (:meth:`ControlScheme.stacked`) on ``(B,)`` arrays; then ``x0`` holds arrays, ``reference`` is a
    :class:`~cartpole_mj.core.reference.StackedSchedule` and every recorded column is ``(n + 1, B)``.

    Parameters
    ----------
    plant : Plant
        Any object with the plant port. Optional methods ``enable()`` / ``disable(estop=False)``
        (the rig adapter has them) are called when a ``safety`` envelope starts / ends the run.
    scheme : ControlScheme
        Reset here (mode, integrator); ``v_bar`` starts at ``x0.x_c_dot``.
    x0 : ExplicitState
        Initial state.
    duration : float
        Run length [s]; ``round(duration / Ts)`` periods are run.
    reference : Schedule
        ``x_c*(t)``.
    recorder : Recorder, optional
        Where rows go (a new one by default).
    progress : callable, optional
        ``progress(k, n)`` every ``progress_every`` periods, and ``progress(n, n)`` exactly once at the
        end (also after an early stop).
    safety : SafetyEnvelope, optional
        Checks measurements and commands and performs the controlled stop (see module docstring);
        it must have been armed (:meth:`SafetyEnvelope.arm`). After the run, ``safety.fault`` says
        why the run stopped early (None if it ran to the end). Without it an exception of the scheme
        or the plant propagates.
    compiled : bool, optional
        Run the periods in compiled code where the plant and every block of the scheme have a
        compiled form (:mod:`cartpole_mj.plant.mujoco_compiled`: a plain MuJoCo plant, no safety
        envelope, no true-state recording; the rows are bit for bit those of the reference path).
        None (default): automatic (:func:`~cartpole_mj.blocks.compiled.compiled_enabled`: once
        loaded in the process, or for a run long enough to pay for loading it; ``CARTPOLE_MJ_COMPILED``
        1 / 0 forces it); False: the pure-Python reference.

    Returns
    -------
    Recorder
        With one row per period plus the final measurement (its command columns NaN). Rows of a
        controlled stop carry the status bit :data:`~cartpole_mj.blocks.safety.STATUS_SAFETY_STOP`.
    """
    ts = plant.control_period
    if abs(ts - scheme.control_period) > 1e-12:
        raise ValueError(f"plant period {ts} s differs from the scheme's {scheme.control_period} s")
    if safety is not None and safety.state != ARMED:  # before the plant is touched
        raise SafetyError(f"not armed (state {safety.state!r}): call SafetyEnvelope.arm() before any motion")
    n = round(duration / ts)
    rec = recorder if recorder is not None else Recorder()
    append = rec.append
    truth = getattr(plant, "true_state", None)  # the state itself, where the measurement is not it
    if truth is not None:
        rec.with_true_state()
        append = _TruthAppend(rec.append, truth)
    constant_ref = len(reference.times) == 1
    x_ref = reference.values[0]
    with interruptible():  # nothing was sent yet: a stop signal aborts the handshake at once
        meas = plant.reset(x0)
    scheme.reset(x0.x_c_dot)
    check = None
    enable = None
    if safety is not None:
        safety.start(meas[0], meas[1], scheme.integrator.v_bar)
        enable = getattr(plant, "enable", None)
        check = safety.check
    step = scheme.step
    pstep = plant.step
    reason = None
    k = 0
    sig_pending = pending_signals()
    driver = _compiled_driver(plant, scheme, compiled, n) if safety is None and truth is None else None
    try:
        # a stop signal (SIGINT, SIGTERM, SIGHUP) is taken here, once per period, where nothing is
        # half-recorded (or by a plant that waits interruptibly): a controlled stop
        with deferred():
            if enable is not None:
                enable()
            if driver is not None and n > 0:  # the periods in compiled code, then (rarely) the rest here
                k, meas = driver.run(k, n, reference, rec, progress, progress_every, sig_pending)
            while k < n:
                if sig_pending:
                    raise take_stop()
                t, x, _ = meas
                if not constant_ref:
                    x_ref = reference(t)
                try:
                    v, cmd, mode, status = step(x, x_ref)
                except Exception as exc:  # under the envelope a controller bug ends in a controlled stop
                    if check is None:
                        raise
                    reason = (safety.check_measurement(t, x)
                              or f"controller raised {type(exc).__name__}: {exc}")
                    break
                if check is not None:
                    # measurement and command are checked before anything is sent; once accepted, the
                    # command counts as sent (safety.last_command), as Ctrl-C may hit while the plant waits
                    reason = check(t, x, v, cmd, status)
                    if reason is not None:
                        break
                if truth is not None:
                    append.mark()  # the true state at t_k, before the plant moves on
                try:
                    meas = pstep(cmd, v)
                except PlantFault as exc:  # the command went out; the answer did not come back
                    if check is None:
                        raise
                    append((t, x[0], x[1], x[2], x[3], v, cmd, math.nan, mode, status, x_ref))
                    reason = str(exc)
                    break
                except Exception as exc:
                    if check is None:
                        raise
                    reason = f"plant raised {type(exc).__name__}: {exc}"
                    break
                append((t, x[0], x[1], x[2], x[3], v, cmd, meas[2], mode, status, x_ref))
                k += 1
                if progress is not None and k % progress_every == 0:
                    progress(k, n)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM / SIGHUP (stopsignals.StopSignal)
        if check is None:
            raise
        reason = stop_reason(exc)
        safety.stop_signal = signal_name(exc)
    except Exception as exc:  # the recorder or a progress callback: still stop under control
        if check is None:
            raise
        reason = f"loop raised {type(exc).__name__}: {exc}"
    if safety is not None:
        with deferred():  # the stop is not cut short: a further stop signal makes it an e-stop
            if reason is not None:
                safety.trip(reason, meas[0])
                meas = _controlled_stop(plant, scheme, safety, meas, append, x_ref)
            elif (disable := getattr(plant, "disable", None)) is not None:
                # a plant that can be disabled is real (or emulates it): never drop a moving command to 0
                if abs(safety.last_command) > safety.config.acceleration * ts:
                    meas = _controlled_stop(plant, scheme, safety, meas, append, x_ref)
                else:
                    disable()
            safety.finish()
    _final_row(append, meas, scheme.mode, reference, constant_ref, x_ref)
    if progress is not None and not (k == n and n > 0 and n % progress_every == 0):
        progress(n, n)  # once per run: a run that reached n on a multiple of progress_every has had it
    return rec


def _compiled_driver(plant: Plant, scheme: ControlScheme, compiled: bool | None, n: int) -> Any:
    """The compiled loop for ``plant`` and ``scheme`` (:mod:`cartpole_mj.plant.mujoco_compiled`), or None:
    not asked for (:func:`~cartpole_mj.blocks.compiled.compiled_enabled`: by default a run of ``n``
    periods too short to pay for loading it), a plant other than a plain MuJoCo plant, or a block
    without a compiled form."""
    if compiled is False or not getattr(plant, "_plain", False):
        return None
    from cartpole_mj.blocks.compiled import compiled_enabled

    if not compiled_enabled(n, compiled, "cartpole_mj.plant.mujoco_compiled"):
        return None
    try:
        from cartpole_mj.plant.mujoco_compiled import driver_for
    except ImportError:  # numba missing: the reference path
        return None
    return driver_for(plant, scheme)


class _TruthAppend:
    """``append`` that adds the plant's true state (:data:`~cartpole_mj.simulation.trajectory.TRUE_STATE`)
    to each row: the one taken by :meth:`mark` just before the plant stepped, else the current one
    (the final row)."""

    __slots__ = ("_append", "_held", "_truth")

    def __init__(self, append: Callable, truth: Callable[[], Any]) -> None:
        self._append, self._truth, self._held = append, truth, None

    def mark(self) -> None:
        """Take the true state of the row about to be recorded (call before the plant steps)."""
        self._held = self._truth()

    def __call__(self, row: tuple[Any, ...]) -> None:
        held = self._held
        self._held = None
        self._append(row + tuple(held if held is not None else self._truth()))


def _final_row(append: Callable, meas: Measurement, mode: Any, reference: Schedule, constant_ref: bool,
               x_ref: Any) -> None:
    """The final measurement: its command columns NaN (arrays of NaN for a batch)."""
    t, x, _ = meas
    nan = math.nan if type(t) is float else np.full(np.shape(t), math.nan)
    zero = 0 if type(t) is float else np.zeros(np.shape(t))
    append((t, x[0], x[1], x[2], x[3], nan, nan, nan, mode, zero,
            reference(t) if not constant_ref else x_ref))


def _controlled_stop(plant: Plant, scheme: ControlScheme, safety: SafetyEnvelope, meas: Measurement,
                     append: Callable, x_ref: float) -> Measurement:
    """Ramp ``v_bar`` to 0 at the deceleration limit, hold it, disable the plant; returns the last
    measurement. The scheme is not evaluated any more (it may be what failed)."""
    ts = plant.control_period
    sent = getattr(plant, "last_command", None)
    cmd = safety.last_command if sent is None or not math.isfinite(sent) else float(sent)
    hold = safety.config.hold_periods
    mode = scheme.mode
    coast = getattr(plant, "coast", None)
    link_lost = False
    zeros = 0
    disable = getattr(plant, "disable", None)
    recording = True
    mark = getattr(append, "mark", None)
    try:
        while zeros < hold:
            if (again := take_pending()) is not None:  # a further stop signal (stopsignals.deferred)
                raise KeyboardInterrupt(again)
            if mark is not None:
                mark()
            nxt = safety.ramp(cmd)
            v = (nxt - cmd) / ts
            t, x, _ = meas
            if link_lost:  # keep ramping on our own clock: the rig may still hear us
                new = coast(nxt, v) if coast is not None else None
            else:
                try:
                    new = plant.step(nxt, v)
                except PlantFault:
                    new = None
                    link_lost = True
                except Exception:  # a broken plant: nothing more can be sent
                    break
                if link_lost and coast is None:
                    break
            safety.last_command = cmd = nxt
            if recording:
                try:
                    append((t, x[0], x[1], x[2], x[3], v, nxt, math.nan if new is None else new[2], mode,
                            STATUS_SAFETY_STOP, x_ref))
                except Exception:  # a broken recorder (it raises again at its end): finish the ramp
                    recording = False
            if new is not None:
                meas = new
            if nxt == 0.0:
                zeros += 1
    except KeyboardInterrupt as exc:  # a second Ctrl-C / stop signal: the rig's own e-stop ramp takes over
        again = exc.args[0] if exc.args and isinstance(exc.args[0], str) else signal_name(exc)
        if safety.fault is None:  # the ramp at the normal end of a run
            safety.trip(f"interrupted ({again}) during the final stop ramp: e-stop sent", meas[0])
            safety.stop_signal = again
        else:
            safety.fault = f"{safety.fault}; interrupted again ({again}) during the stop ramp: e-stop sent"
        if disable is not None:
            disable(estop=True)
        return meas
    if disable is not None:
        disable(estop=link_lost)
    return meas
