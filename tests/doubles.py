"""Test doubles shared by the safety and rig tests: misbehaving 'controllers' with the law interface."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Push:
    """A 'controller' that accelerates the cart towards +x (drives it to the track end)."""

    accel: float = 5.0
    name: str = "push"

    def __call__(self, x, x_c_ref):
        return self.accel, 0

    def storage(self, x, x_c_ref):
        return 0.0


@dataclass(frozen=True)
class Raises:
    """A controller with a bug: pushes with ``accel`` until the cart passes x_c = 0.05 m, then raises."""

    exc_type: type[Exception] = ZeroDivisionError
    message: str = "bug in the law"
    accel: float = 2.0
    name: str = "raises"

    def __call__(self, x, x_c_ref):
        if x[1] > 0.05:
            raise self.exc_type(self.message)
        return self.accel, 0

    def storage(self, x, x_c_ref):
        return 0.0


def sigint_default() -> None:
    """``preexec_fn`` for a subprocess a test interrupts with SIGINT: restore its default action.

    A shell without job control starts background jobs (``cmd &``) with SIGINT ignored, children
    inherit that, and Python then installs no KeyboardInterrupt handler: the test's Ctrl-C would
    be lost whenever the suite itself runs in such a job (as CI scripts may)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def stop_signals_default() -> None:
    """``preexec_fn`` for a subprocess a test stops with SIGINT, SIGTERM or SIGHUP: restore their
    default actions (:func:`sigint_default`; and a suite run under ``nohup`` starts every child with
    SIGHUP ignored, which the commands respect as they should: the test's SIGHUP would be lost)."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
