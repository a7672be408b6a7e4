"""Swing-up laws by name (issue 13): the registry, the handover through the basin selector, the batch."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.selector import BasinSelector, Selector
from cartpole_mj.compose.registry import (
    SWINGUP_LAW_HELP,
    SWINGUP_LAWS,
    DesignSpec,
    SwingUpContext,
    make_swingup_law,
    register_swingup_law,
)
from cartpole_mj.compose.robust import basin_selector_for, build_swingup_scheme
from cartpole_mj.compose.simulate import THESIS_X0, RunConfig, design_plant, simulate, simulate_batch
from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp
from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.params import ParameterError, Physical, PlantParams, SwingUpGains

LIMITS = CommandLimits(3.0, 30.0)
REST = THESIS_X0._replace(theta_dot=0.0)


def test_registry_names_thesis_first_and_energy_pumping() -> None:
    assert list(SWINGUP_LAWS)[:2] == ["thesis", "energy-pumping"]
    assert set(SWINGUP_LAW_HELP) == set(SWINGUP_LAWS)
    ctx = SwingUpContext("explicit", SwingUpGains(), DesignSpec(), LIMITS, 0.001)
    assert isinstance(make_swingup_law("thesis", ctx), ExplicitSwingUp)
    ep = make_swingup_law("energy-pumping", ctx)
    assert isinstance(ep.law, EnergyPumpingSwingUp) and ep.gains.a_pump + ep.gains.a_cart <= 30.0
    assert ctx.nominal_plant().acceleration_limit == 30.0 and ctx.nominal_plant().track_half_length == 1.0
    with pytest.raises(ParameterError, match=r"^swingup: unknown swing-up law .bogus.; choose from thesis"):
        make_swingup_law("bogus", ctx)


def test_a_registered_factory_gets_the_run_context() -> None:
    seen: list[SwingUpContext] = []

    def factory(ctx: SwingUpContext) -> EnergyPumpingSwingUp:
        seen.append(ctx)
        return EnergyPumpingSwingUp(physical=ctx.spec.physical)

    register_swingup_law("test-law", factory, "a test law")
    try:
        cfg = RunConfig(swingup_law="test-law", plant="snf", duration=0.01, x0=REST)
        res = simulate(cfg)
        assert isinstance(res.scheme.swingup, EnergyPumpingSwingUp)
        assert isinstance(res.scheme.selector, BasinSelector)
        ctx = seen[-1]
        assert ctx.x0 == REST and ctx.control_period == 0.001 and ctx.limits == LIMITS
        assert ctx.plant == cfg.plant_params and ctx.scheme == "explicit"  # no mismatch: the plant
        # a declared nominal (mismatch study, every sweep): the design sees the nominal plant only
        true = PlantParams(kv=100.0, m_p=1.0, track_half_length=0.8)
        nominal = design_plant(RunConfig(plant_params=true, nominal=Physical(l=0.5)))
        assert nominal.l == 0.5 and nominal.kv == PlantParams().kv and nominal.m_p == PlantParams().m_p
        assert nominal.track_half_length == 0.8
        assert design_plant(RunConfig(plant_params=true)) == true
    finally:
        del SWINGUP_LAWS["test-law"], SWINGUP_LAW_HELP["test-law"]


def test_thesis_keeps_its_selector_and_every_other_law_uses_the_basin_selector() -> None:
    spec = DesignSpec()
    args = (SwingUpGains(), Selector().thresholds, spec, 0.001, LIMITS)
    thesis = build_swingup_scheme("thesis", "explicit", None, *args)
    assert type(thesis.selector) is Selector and thesis.stabilizer.name == "pid-pbc"
    robust = build_swingup_scheme("thesis", "explicit", None, *args, robust=True)
    assert robust.selector == basin_selector_for("lqr", spec, LIMITS)
    for rob in (False, True):  # --robust adds nothing to a non-thesis law
        ep = build_swingup_scheme("energy-pumping", "explicit", None, *args, robust=rob)
        assert ep.selector == basin_selector_for("lqr", spec, LIMITS) and ep.stabilizer.name == "lqr"
        assert isinstance(ep.swingup.law, EnergyPumpingSwingUp)  # inside the adaptive-target block
    implicit = build_swingup_scheme("energy-pumping", "implicit", None, *args)  # LQR unless named
    assert implicit.selector == ep.selector and implicit.stabilizer.name == "lqr"


def test_bad_law_name_in_a_run_config_names_the_key() -> None:
    with pytest.raises(ParameterError, match=r"^swingup"):
        RunConfig(swingup_law="fast")
    assert RunConfig().swingup_law == "thesis"


@pytest.mark.parametrize("x0", [THESIS_X0, REST], ids=["thesis-start", "hanging-rest"])
def test_energy_pumping_stabilises_within_3_s_on_the_default_plant(x0) -> None:
    m = simulate(RunConfig(swingup_law="energy-pumping", duration=5.0, x0=x0)).metrics
    assert m["stabilized"] is True and m["n_switches_to_swingup"] == 0
    assert m["time_to_stabilize"] is not None and m["time_to_stabilize"] <= 3.0
    assert m["max_abs_x_c"] < 1.0 and m["max_abs_velocity_command"] <= 3.0


def test_energy_pumping_runs_in_the_batch_engine_like_one_run() -> None:
    configs = [RunConfig(swingup_law="energy-pumping", duration=2.5, x0=x0,
                         plant_params=PlantParams(kv=kv))
               for x0, kv in ((THESIS_X0, 325.0), (REST, 1000.0))]
    batch = simulate_batch(configs)
    for cfg, res in zip(configs, batch, strict=True):
        one = simulate(cfg)
        for col in ("theta", "x_c", "v_bar", "mode"):
            np.testing.assert_allclose(res.trajectory[col], one.trajectory[col], rtol=0, atol=1e-8)
        assert res.metrics["switch_time"] == one.metrics["switch_time"]


def test_the_optimal_law_is_registered_as_per_run_and_with_its_suite_bound() -> None:
    """``optimal`` keeps a clock (per-run loop only) and plans on the suite with the motor as its limit."""
    from cartpole_mj.compose.optimal_swingup import SUITE_ACCELERATION
    from cartpole_mj.compose.registry import SWINGUP_LAW_PER_RUN, SWINGUP_LAW_SUITE_ACCELERATION
    from cartpole_mj.compose.simulate import per_run_only

    assert "optimal" in SWINGUP_LAWS and "optimal" in SWINGUP_LAW_PER_RUN
    assert SWINGUP_LAW_SUITE_ACCELERATION == {"optimal": SUITE_ACCELERATION}
    assert per_run_only(RunConfig(swingup_law="optimal"))
    assert per_run_only(RunConfig(robust=True)) and not per_run_only(RunConfig())
    assert not per_run_only(RunConfig(swingup_law="energy-pumping", robust=True))
    # refused before any design is computed (the design takes minutes)
    with pytest.raises(ValueError, match=r"per-run state .*optimal"):
        simulate_batch([RunConfig(duration=0.1), RunConfig(swingup_law="optimal", duration=0.1)])


def test_a_per_run_law_in_a_sweep_runs_on_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """The sweep runner routes laws registered ``per_run`` to the per-run loop, never the batch."""
    from cartpole_mj.compose.registry import SWINGUP_LAW_PER_RUN
    from cartpole_mj.sweep import runner

    calls: list[int] = []
    real = runner.simulate_batch
    monkeypatch.setattr(runner, "simulate_batch",
                        lambda cfgs, *a, **k: calls.append(len(cfgs)) or real(cfgs, *a, **k))
    monkeypatch.setattr(runner, "BATCH_MIN", 2)
    register_swingup_law("clocked", lambda ctx: make_swingup_law("energy-pumping", ctx), "test", per_run=True)
    try:
        assert "clocked" in SWINGUP_LAW_PER_RUN
        from cartpole_mj.plant.sensing import SensorSpec

        setups = [runner.RunSetup(RunConfig(swingup_law="clocked", duration=0.05), SensorSpec(), 0.0, None)
                  for _ in range(3)]
        out = runner.run_setups(setups, engine="batch")
        assert calls == [] and [engine for _, engine in out] == ["loop"] * 3
    finally:
        del SWINGUP_LAWS["clocked"], SWINGUP_LAW_HELP["clocked"]
        SWINGUP_LAW_PER_RUN.discard("clocked")


def test_on_the_suite_the_optimal_law_gets_its_acceleration_bound_and_the_task() -> None:
    from cartpole_mj.compose.optimal_swingup import SUITE_ACCELERATION
    from cartpole_mj.envs.suite_design import design_for_suite
    from cartpole_mj.plant.suite_plant import load_suite, suite_pendulum

    env = load_suite("swingup", 0)
    design = design_for_suite(suite_pendulum(env.physics), candidates=0, refine=0)
    env.close()
    assert design.limits_for("energy-pumping") == design.limits  # the adapter's acceleration budget
    opt = design.limits_for("optimal")
    assert opt.acceleration == SUITE_ACCELERATION > design.limits.acceleration
    assert opt.velocity == design.limits.velocity
    ctx = design.context("explicit", None, "optimal", "balance")
    assert ctx.suite_task == "balance" and ctx.limits == opt
    assert design.context().suite_task == "swingup" and design.context().limits == design.limits
