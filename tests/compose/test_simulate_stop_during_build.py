"""A stop signal while ``simulate`` builds its MuJoCo plant is raised once the plant is built.

Inside MuJoCo's argument conversion a signal's ``KeyboardInterrupt`` is swallowed by pybind11, which
then reports "incompatible function arguments" (a ``TypeError``, seen in CI as exit 1 instead of 143
for ``experiment`` on SIGTERM); ``simulate`` therefore builds the plant inside ``deferred()``.
"""

from __future__ import annotations

import os
import signal

import pytest

import cartpole_mj.compose.simulate as simulate_mod
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.stopsignals import StopSignal, stop_signals


def test_a_sigterm_during_the_build_is_a_stop_after_the_build(monkeypatch: pytest.MonkeyPatch) -> None:
    built = []
    real = simulate_mod.make_plant

    def make_plant(config):
        os.kill(os.getpid(), signal.SIGTERM)  # arrives here, in the middle of the build
        plant = real(config)
        built.append(plant)
        return plant

    monkeypatch.setattr(simulate_mod, "make_plant", make_plant)
    previous = signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the suite may run under nohup / a handler
    try:
        with stop_signals(), pytest.raises(StopSignal) as info:
            simulate(RunConfig(duration=0.05))
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert info.value.signame == "SIGTERM"
    assert len(built) == 1  # the build ran to its end before the stop was raised
