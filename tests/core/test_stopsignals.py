"""``cartpole_mj.core.stopsignals``: SIGINT, SIGTERM, SIGHUP as one exception; deferred sections; the
control loop's controlled stop on every stop signal (in process: the signals are sent to ourselves
while :func:`stop_signals` is installed)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.core.reference import Schedule
from cartpole_mj.core.stopsignals import (
    StopSignal,
    deferred,
    interruptible,
    stop_once,
    stop_signals,
    take_pending,
)
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import Recorder
from tests.blocks.test_safety import FaultyPlant, armed, assert_controlled_stop, scheme_with

SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


@pytest.fixture(autouse=True)
def _stop_signals_at_their_defaults():
    """Each test starts with the three signals' default actions, SIGINT with Python's own handler (a
    suite run under ``nohup`` starts with SIGHUP ignored, one in a background job with SIGINT
    ignored, which ``stop_signals`` rightly keeps ignored); the previous ones come back."""
    previous = {sig: signal.signal(sig, signal.SIG_DFL) for sig in (signal.SIGTERM, signal.SIGHUP)}
    previous[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
MOVING = ExplicitState(0.05, 0.0, 0.0, 0.4)


def _kill(sig: int) -> None:
    os.kill(os.getpid(), sig)


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_each_stop_signal_raises_one_exception_and_the_handlers_come_back(sig):
    before = {s: signal.getsignal(s) for s in SIGNALS}
    with stop_signals(), pytest.raises(StopSignal) as exc:
        _kill(sig)
        for _ in range(1000):  # the handler runs at the next bytecode boundary
            pass
    assert isinstance(exc.value, KeyboardInterrupt)
    assert exc.value.signame == sig.name and exc.value.exit_code == 128 + sig
    assert {s: signal.getsignal(s) for s in SIGNALS} == before


def test_an_ignored_signal_stays_ignored():
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # nohup
    try:
        with stop_signals():
            _kill(signal.SIGHUP)
            assert take_pending() is None
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_deferred_records_the_signal_and_raises_it_on_leaving():
    with stop_signals():
        with deferred():
            _kill(signal.SIGTERM)
            for _ in range(1000):
                pass
            assert take_pending() == "SIGTERM" and take_pending() is None
        with pytest.raises(StopSignal, match="SIGHUP"), deferred():
            _kill(signal.SIGHUP)
            for _ in range(1000):
                pass
        with deferred(), pytest.raises(StopSignal, match="SIGTERM"), interruptible():
            _kill(signal.SIGTERM)
            for _ in range(1000):
                pass


def test_without_stop_signals_the_sections_change_nothing():
    with deferred(), interruptible():
        assert take_pending() is None


class _SignalAt(FaultyPlant):
    """A plant that sends this process ``sig`` at step ``at`` (and again at the ``again``-th step of
    the stop ramp, if given); it can be enabled and disabled like the rig adapter."""

    def __init__(self, sig: int, at: int, again: int | None = None) -> None:
        super().__init__(at, lambda meas: meas)
        self.sig, self.again, self.enabled, self.stop_steps = sig, again, False, 0

    def enable(self) -> None:
        self.enabled = True

    def step(self, v_bar, v):
        meas = super().step(v_bar, v)
        if self.k == self.at:
            _kill(self.sig)
        elif self.k > self.at:
            self.stop_steps += 1
            if self.stop_steps == self.again:
                _kill(self.sig)
        return meas


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
def test_a_stop_signal_in_the_loop_is_a_controlled_stop(sig):
    p = PlantParams()
    plant = _SignalAt(sig, at=200)
    safety = armed(p)
    with stop_signals(), deferred():
        rec = run_loop(plant, scheme_with(_Cruise()), MOVING, 5.0, Schedule(), safety=safety)
        assert take_pending() is None
    reason = "interrupted (Ctrl-C)" if sig == signal.SIGINT else f"interrupted ({sig.name})"
    assert safety.fault == reason and safety.stop_signal == sig.name
    assert plant.disabled is False  # disabled, no e-stop: the ramp went to 0
    assert_controlled_stop(rec.columns(), p, plant.sent)
    assert 200 <= plant.k < 400


def test_a_second_stop_signal_during_the_ramp_sends_the_e_stop():
    p = PlantParams()
    plant = _SignalAt(signal.SIGTERM, at=200, again=3)
    safety = armed(p)
    with stop_signals(), deferred():
        run_loop(plant, scheme_with(_Cruise()), MOVING, 5.0, Schedule(), safety=safety)
    assert plant.disabled is True
    assert "interrupted again (SIGTERM) during the stop ramp: e-stop sent" in safety.fault


class _BrokenRecorder(Recorder):
    """Raises from row ``at`` on (a full disk, a bug in a sink)."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.n = at, 0

    def append(self, row) -> None:
        self.n += 1
        if self.n >= self.at:
            raise OSError(28, "No space left on device")
        super().append(row)


def test_a_recorder_that_raises_still_ends_in_a_complete_stop_ramp():
    p = PlantParams()
    plant = _SignalAt(signal.SIGTERM, at=10**9)  # never signals
    safety = armed(p)
    with pytest.raises(OSError, match="No space"):  # raised again by the final row: after the stop
        run_loop(plant, scheme_with(_Cruise()), MOVING, 1.0, Schedule(), recorder=_BrokenRecorder(100),
                 safety=safety)
    assert "loop raised OSError" in safety.fault and safety.state == "stopped"
    assert plant.disabled is False and plant.sent[-1] == 0.0  # ramped to 0, then disabled
    assert max(abs(a - b) for a, b in zip(plant.sent, plant.sent[1:], strict=False)) \
        <= p.acceleration_limit * 0.001 * (1 + 1e-9)


class _Cruise:
    """A 'law' holding the cart's speed (v = 0): the cart keeps moving at x_c_dot0."""

    name = "cruise"

    def __call__(self, x, x_c_ref):
        return 0.0, 0

    def storage(self, x, x_c_ref):
        return 0.0


def test_stop_once_lets_the_cleanup_of_the_first_signal_finish() -> None:
    """sweep / experiment: the first signal raises, a second one during the cleanup is recorded, not
    raised, so temporary files are removed and the claim given up all the same."""
    cleaned: list[str] = []
    caught: list[str] = []
    with stop_signals():
        try:
            with stop_once():
                try:
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(5.0)  # the signal ends the sleep at once
                finally:
                    os.kill(os.getpid(), signal.SIGHUP)
                    time.sleep(0.05)  # a raise would happen here
                    cleaned.append("done")
        except StopSignal as exc:
            caught.append(exc.signame)
    assert cleaned == ["done"]
    assert caught == ["SIGTERM"]
