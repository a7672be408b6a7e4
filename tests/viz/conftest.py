"""Fixtures of the visualisation tests: one short run that switches."""

from __future__ import annotations

import pytest

from cartpole_mj.compose.simulate import RunConfig, RunResult, simulate


@pytest.fixture(scope="session")
def switching_run() -> RunResult:
    """The default full explicit scheme, long enough to switch to the stabiliser once."""
    result = simulate(RunConfig(duration=20.0))
    assert result.metrics["switch_time"] is not None, "the default scheme no longer switches within 20 s"
    return result
