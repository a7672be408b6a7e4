"""Stop signals: SIGINT (Ctrl-C), SIGTERM (``kill``, ``timeout``, systemd) and SIGHUP end every
long-running command the same way.

:func:`stop_signals` (installed by :func:`cartpole_mj.cli.main` around every subcommand) turns each of
them into one exception, :class:`StopSignal` (a :class:`KeyboardInterrupt`, so every existing Ctrl-C
path -- the control loop's controlled stop included -- handles all three), and restores the previous
handlers afterwards. A signal that is ignored when it is installed (``nohup``, a background job
without job control) stays ignored.

An exception raised at an arbitrary bytecode can leave bookkeeping half-done (a row recorded in one
list and not the next), so code that must not be cut short (the control loop, the stop ramp of the
rig, writing the results) runs inside :func:`deferred`: a stop signal arriving there is recorded, not
raised, and the code looks at it where stopping is safe (:func:`pending_signals` once per control
period, :func:`take_pending`). Inside a deferred section, :func:`interruptible` marks what a signal
may abort at once (a handshake, the design, the rig adapter's wait for the next packet). Leaving a
deferred section into code that raises, or entering an interruptible section, raises a recorded
signal. Without :func:`stop_signals` (library use) these
sections change nothing: Python's own Ctrl-C handling applies.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

__all__ = ["STOP_SIGNALS", "StopSignal", "deferred", "exit_code", "interruptible", "pending_signals",
           "signal_name", "stop_once", "stop_reason", "stop_signals", "take_pending", "take_stop"]

STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
"""The signals that stop a command (SIGHUP where the platform has it)."""


class StopSignal(KeyboardInterrupt):
    """A stop signal received by the process (see module docstring).

    Attributes
    ----------
    signum : int
        The signal number.
    signame : str
        ``SIGINT``, ``SIGTERM`` or ``SIGHUP``.
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.signame = signal.Signals(signum).name
        super().__init__(self.signame)

    @property
    def exit_code(self) -> int:
        """``128 + signum``, the status a shell reports for a command the signal ended."""
        return 128 + self.signum


def signal_name(exc: BaseException) -> str:
    """The signal behind ``exc``: its ``signame``, ``SIGINT`` for a plain KeyboardInterrupt."""
    return getattr(exc, "signame", "SIGINT")


def stop_reason(exc: BaseException) -> str:
    """``interrupted (Ctrl-C)`` for SIGINT, ``interrupted (SIGTERM)`` etc. for the others."""
    name = signal_name(exc)
    return "interrupted (Ctrl-C)" if name == "SIGINT" else f"interrupted ({name})"


def exit_code(exc: BaseException) -> int:
    """The exit status for a command ended by ``exc`` (130 for a plain KeyboardInterrupt)."""
    return getattr(exc, "exit_code", 130)


class _State:
    def __init__(self) -> None:
        self.installed = False
        self.pid = 0
        self.modes: list[bool] = [True]  # top: True = raise at once, False = record (deferred)
        self.pending: list[int] = []
        self.once = 0  # depth of stop_once() blocks
        self.fired = False  # a StopSignal was raised inside the outermost stop_once()


_state = _State()


def _handler(signum: int, frame: object) -> None:
    if os.getpid() != _state.pid:  # a forked child inherited the handler: the default action
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    if _state.once and _state.fired:  # already stopping: let the cleanup finish
        _state.pending.append(signum)
        return
    if _state.modes[-1]:
        _state.fired = bool(_state.once)
        raise StopSignal(signum)
    _state.pending.append(signum)


@contextlib.contextmanager
def stop_signals() -> Iterator[None]:
    """Turn :data:`STOP_SIGNALS` into :class:`StopSignal` inside the block (main thread only; a
    signal ignored now stays ignored); the previous handlers are restored on leaving."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    saved = (_state.installed, _state.pid, _state.modes, _state.pending)
    _state.installed, _state.pid, _state.modes, _state.pending = True, os.getpid(), [True], []
    try:
        for sig in STOP_SIGNALS:
            current = signal.getsignal(sig)
            if current is signal.SIG_IGN:
                continue
            previous[sig] = signal.SIG_DFL if current is None else current
            signal.signal(sig, _handler)
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _state.installed, _state.pid, _state.modes, _state.pending = saved


@contextlib.contextmanager
def stop_once() -> Iterator[None]:
    """Raise the first stop signal inside the block, record the later ones (the cleanup that the
    first one started -- removing temporary files, giving up a claim -- is not cut short); used by
    ``sweep`` and ``experiment``, whose stop has nothing left to escalate to."""
    if not _state.installed:
        yield
        return
    _state.once += 1
    try:
        yield
    finally:
        _state.once -= 1
        if not _state.once:
            _state.fired = False
            _state.pending.clear()


def _raise_pending() -> None:
    if _state.pending and _state.modes[-1]:
        signum = _state.pending[0]
        _state.pending.clear()
        raise StopSignal(signum)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Record stop signals arriving inside instead of raising them (see module docstring)."""
    if not _state.installed:
        yield
        return
    _state.modes.append(False)
    ok = False
    try:
        yield
        ok = True
    finally:
        _state.modes.pop()
        if ok:
            _raise_pending()


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Let a stop signal abort the block at once, also inside :func:`deferred`; a signal recorded
    before it is raised on entry."""
    if not _state.installed:
        yield
        return
    _state.modes.append(True)
    try:
        _raise_pending()
        yield
    finally:
        _state.modes.pop()


def pending_signals() -> list[int]:
    """The live record of stop signals received inside :func:`deferred` (empty without
    :func:`stop_signals`): a hot loop tests it once per iteration (``if pending:``) and raises
    :func:`take_stop` at a point where stopping is safe."""
    return _state.pending


def take_stop() -> StopSignal:
    """The first recorded stop signal as a :class:`StopSignal` (to raise), clearing the record."""
    signum = _state.pending[0]
    _state.pending.clear()
    return StopSignal(signum)


def take_pending() -> str | None:
    """The first stop signal recorded (by name) since the last call, clearing the record; None."""
    if not _state.pending:
        return None
    signum = _state.pending[0]
    _state.pending.clear()
    return signal.Signals(signum).name
