"""The adaptive target (compose/adaptive.py) in the compiled period equals the Python block bit for
bit: commands, updates of Ebar*, its history and its state after the run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

pytest.importorskip("numba")

from cartpole_mj.blocks import _kernels
from cartpole_mj.blocks import compiled as cp
from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import Selector
from cartpole_mj.compose.adaptive import SIDE_BAND, AdaptiveSwingUp, EnergyAdaptation
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.controllers.implicit_swingup import ImplicitSwingUp
from cartpole_mj.controllers.lqr import LQR
from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, Physical, SwingUpGains
from cartpole_mj.design.errors import DesignError


def test_the_kernel_uses_the_blocks_side_band() -> None:
    assert _kernels._SIDE_BAND == SIDE_BAND


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(implicit=st.booleans(), l=st.floats(0.2, 0.6), e0=st.floats(0.0, 1.0), gamma=st.floats(0.1, 2.0),
       e_target=st.floats(-0.2, 0.3), seed=st.integers(0, 2**31))
def test_adaptive_swingup_in_the_compiled_period_equals_the_block(implicit: bool, l: float, e0: float,
                                                                 gamma: float, e_target: float,
                                                                 seed: int) -> None:
    ph = Physical(l=l)
    gains = SwingUpGains(Ebar_star=e0)
    law = (ImplicitSwingUp if implicit else ExplicitSwingUp)(gains, ph)
    try:
        block = AdaptiveSwingUp(law, ph, EnergyAdaptation(gamma=gamma, E_target=e_target))
    except (DesignError, ParameterError):  # gains outside the singularity-free design (4.11)
        assume(False)
    scheme = ControlScheme(block, LQR((-40.0, -2.0, -8.0, -3.0)), Selector(), 1e-3,
                           CommandLimits(2.0, 30.0), l, fixed_mode="swingup")
    twin = AdaptiveSwingUp(law, ph, EnergyAdaptation(gamma=gamma, E_target=e_target))
    ref = ControlScheme(twin, LQR((-40.0, -2.0, -8.0, -3.0)), Selector(), 1e-3, CommandLimits(2.0, 30.0), l,
                        fixed_mode="swingup")
    cs = cp.compile_scheme(scheme)
    assert cs is not None
    scheme.reset()
    ref.reset()
    cs.load(scheme)
    out = np.empty(4)
    rng = np.random.default_rng(seed)
    # swings of growing amplitude through the bottom and near the top: half-swings end, Ebar* adapts
    for k in range(1500):
        amp = 0.5 + 2.6 * k / 1500 + rng.normal(0.0, 0.05)
        phase = 2 * math.pi * k / 300
        x = ExplicitState(math.pi + amp * math.sin(phase), 0.1 * math.sin(phase / 3),
                          amp * 2 * math.pi / 0.3 * math.cos(phase), rng.normal(0.0, 0.1))
        v, cmd, _, status = ref.step(x, 0.0)
        assert _kernels.period(cs.codes[0], cs.gains[0], cs.limits[0], cs.state[0], *x, 0.0, out, True) == 0
        assert _same(out[0], v) and _same(out[1], cmd) and out[3] == int(status), k
    cs.store(scheme)
    assert twin.n_updates > 0
    assert (block.Ebar_star, block.side, block.pass_cos, block.pass_energy, block.last_pass, block.n_updates,
            block.history) == (twin.Ebar_star, twin.side, twin.pass_cos, twin.pass_energy, twin.last_pass,
                               twin.n_updates, twin.history)
    assert block.law == twin.law


def test_robust_preset_run_is_bit_for_bit_and_hands_over_at_3_579() -> None:
    cfg = RunConfig(robust=True, duration=4.0)
    fast, ref = simulate(cfg, compiled=True), simulate(cfg, compiled=False)
    for c in ref.trajectory.columns:
        assert np.array_equal(fast.trajectory[c], ref.trajectory[c], equal_nan=True), c
    assert fast.metrics == {**ref.metrics, "wall_time_s": fast.metrics["wall_time_s"]}
    assert ref.metrics["switch_time"] == 3.579
