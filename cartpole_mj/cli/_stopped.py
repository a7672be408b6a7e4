"""Stop signals of long-running commands (``sweep``, ``experiment``): SIGINT, SIGTERM and SIGHUP alike.

Inside :func:`stop_on_signals` each of them raises :class:`Stopped` in the main thread, once (a
repeated signal while the command cleans up is ignored, so the cleanup finishes): the command's
``finally`` blocks remove temporary files and give up their claims, and the command prints one
line saying how to continue and exits ``128 + signal`` (130, 143, 129), as a shell reports it.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

__all__ = ["STOP_SIGNALS", "Stopped", "stop_on_signals"]

STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


class Stopped(KeyboardInterrupt):
    """A stop signal arrived (``signum``); a KeyboardInterrupt, so every handler of Ctrl-C applies."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def name(self) -> str:
        """``"SIGTERM"`` etc."""
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """``128 + signum``."""
        return 128 + self.signum


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """Turn SIGINT / SIGTERM / SIGHUP into :class:`Stopped` while the block runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []

    def handler(signum: int, _frame: Any) -> None:
        if fired:
            return  # already stopping: let the cleanup finish
        fired.append(signum)
        raise Stopped(signum)

    old = {}
    for sig in STOP_SIGNALS:
        with contextlib.suppress(OSError, ValueError):
            old[sig] = signal.signal(sig, handler)
    try:
        yield
    except KeyboardInterrupt as exc:  # a Ctrl-C raised before our handler was in place
        if isinstance(exc, Stopped):
            raise
        raise Stopped(signal.SIGINT) from None
    finally:
        for sig, h in old.items():
            with contextlib.suppress(OSError, ValueError, TypeError):
                signal.signal(sig, h)
