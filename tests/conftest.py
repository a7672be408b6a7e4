"""Shared fixtures."""

from __future__ import annotations

import pytest

from cartpole_mj.params import Physical


@pytest.fixture(params=[0.0, 0.0276], ids=["r1=0", "r1=0.0276"])
def physical(request: pytest.FixtureRequest) -> Physical:
    """The thesis pendulum without and with joint friction."""
    return Physical(r1=request.param)
