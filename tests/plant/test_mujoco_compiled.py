"""The compiled single run (plant/mujoco_compiled.py: the period inside mj_step through mjcb_control)
gives the rows, the progress reports, the recorder blocks and the health of the reference loop, bit
for bit, on held-out plants and schemes; bad states and infinite angles are handed to the reference."""

from __future__ import annotations

import math
import signal
import threading

import mujoco
import numpy as np
import pytest

pytest.importorskip("numba")

from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.core.reference import parse_schedule
from cartpole_mj.core.stopsignals import pending_signals
from cartpole_mj.plant.mujoco_compiled import driver_for
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import Recorder


def _equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for c in a:
        assert np.array_equal(a[c], b[c], equal_nan=True), (c, np.flatnonzero(a[c] != b[c])[:5])


def _both(config: RunConfig, x0: ExplicitState | None = None, duration: float | None = None,
          **kw) -> tuple[dict, dict, list, list]:
    out = []
    for compiled in (True, False):
        plant = make_plant(config)
        scheme = make_scheme(config, plant)
        assert compiled is False or driver_for(plant, scheme) is not None
        rec = run_loop(plant, scheme, x0 or config.x0, duration or config.duration, config.x_ref,
                       compiled=compiled, **kw)
        out.append((rec.columns(), plant.instability()))
    return out[0][0], out[1][0], out[0][1], out[1][1]


def test_thesis_run_is_bit_for_bit_and_switches_at_11_808() -> None:
    cfg = RunConfig(duration=13.0)
    fast, ref = simulate(cfg, compiled=True), simulate(cfg, compiled=False)
    _equal(fast.trajectory.columns, ref.trajectory.columns)
    assert fast.metrics["switch_time"] == ref.metrics["switch_time"] == 11.808


@pytest.mark.parametrize("config", [
    RunConfig(scheme="implicit", duration=6.0, x0=ExplicitState(3.0, 0.0, 0.0, 0.0)),
    RunConfig(stabilizer="lqr", duration=4.0, x0=ExplicitState(2.6, 0.1, 1.0, 0.0),
              x_ref=parse_schedule("0:0,1.5:0.3,3:-0.2")),
    RunConfig(stabilizer="ida-pbc", mode="stabilizer", duration=3.0, x0=ExplicitState(0.2, 0.0, 0.0, 0.0),
              plant_params=PlantParams(m_p=0.27, kv=410.0, r1=0.02, timestep=0.0005)),
    RunConfig(mode="swingup", duration=2.0, control_period=0.002),
], ids=["implicit", "lqr-schedule", "ida-substeps-heldout-plant", "swingup-2ms"])
def test_held_out_schemes_and_plants_are_bit_for_bit(config: RunConfig) -> None:
    fast, ref, h_fast, h_ref = _both(config)
    _equal(fast, ref)
    assert h_fast == h_ref


@pytest.mark.parametrize("implicit", [False, True])
def test_energy_pumping_with_the_basin_selector_is_bit_for_bit(implicit: bool) -> None:
    """The pumping law itself (the registry wraps it in the adaptive block, which is not compiled)."""
    from cartpole_mj.blocks.scheme import ControlScheme
    from cartpole_mj.blocks.selector import BasinSelector
    from cartpole_mj.controllers.energy_pumping import EnergyPumpingSwingUp, ImplicitEnergyPumpingSwingUp
    from cartpole_mj.controllers.lqr import LQR
    from cartpole_mj.core.params import EnergyPumpingGains, Physical

    cfg = RunConfig(duration=4.0, plant_params=PlantParams(m_c=0.9, l=0.42, track_half_length=0.8))
    law = (ImplicitEnergyPumpingSwingUp if implicit else EnergyPumpingSwingUp)(
        EnergyPumpingGains(a_guard=15.0, x_guard=0.6), Physical(l=0.42))
    P = ((60.0, 2.0, 8.0, 3.0), (2.0, 10.0, 3.0, 4.0), (8.0, 3.0, 5.0, 1.0), (3.0, 4.0, 1.0, 6.0))
    rows = []
    for compiled in (True, False):
        plant = make_plant(cfg)
        scheme = ControlScheme(law, LQR((-60.0, -3.0, -9.0, -4.0)), BasinSelector(P, 2.0, 8.0, 0.45), 1e-3,
                               plant.limits, 0.42)
        rows.append(run_loop(plant, scheme, cfg.x0, cfg.duration, cfg.x_ref, compiled=compiled).columns())
    _equal(rows[0], rows[1])


def test_progress_and_recorder_blocks_are_those_of_the_reference() -> None:
    cfg = RunConfig(duration=2.3)
    seen = []
    for compiled in (True, False):
        blocks, calls = [], []
        plant = make_plant(cfg)
        rec = Recorder(chunk=97, sink=lambda b, out=blocks: out.append({k: v.copy() for k, v in b.items()}))
        run_loop(plant, make_scheme(cfg, plant), cfg.x0, cfg.duration, cfg.x_ref, rec,
                 progress=lambda k, n, out=calls: out.append((k, n)), progress_every=250,
                 compiled=compiled)
        rec.flush()
        seen.append((blocks, calls))
    (b1, c1), (b2, c2) = seen
    assert c1 == c2 and c1[-1] == (2300, 2300)
    assert [len(b["t"]) for b in b1] == [len(b["t"]) for b in b2]
    for x, y in zip(b1, b2, strict=True):
        _equal(x, y)


@pytest.mark.parametrize("x0", [ExplicitState(math.pi, 0.0, 5e10, 0.0),   # MuJoCo resets a bad qvel
                                ExplicitState(0.3, 0.0, 2e9, 0.0),        # blows up within a few periods
                                ExplicitState(math.pi, 0.0, math.nan, 0.0)])
def test_bad_states_are_handed_to_the_reference(x0: ExplicitState) -> None:
    cfg = RunConfig(duration=0.5)
    fast, ref, h_fast, h_ref = _both(cfg, x0=x0)
    _equal(fast, ref)
    assert h_fast == h_ref


def test_an_infinite_angle_raises_as_in_the_reference() -> None:
    cfg = RunConfig(duration=0.2)
    errors = []
    for compiled in (True, False):
        plant = make_plant(cfg)
        rec = Recorder()
        with pytest.raises(ValueError) as exc:
            run_loop(plant, make_scheme(cfg, plant), ExplicitState(math.inf, 0.0, 0.0, 0.0), cfg.duration,
                     cfg.x_ref, rec, compiled=compiled)
        errors.append((str(exc.value), len(rec._rows)))
    assert errors[0] == errors[1]


def test_the_previous_callback_is_restored_and_other_data_are_not_touched() -> None:
    cfg = RunConfig(duration=0.3)
    plants = [make_plant(cfg) for _ in range(2)]
    schemes = [make_scheme(cfg, p) for p in plants]
    other = mujoco.MjData(plants[0].model)
    calls = []

    def callback(m, d) -> None:  # another user's callback: sees every data but the compiled run's
        calls.append(d.time)

    mujoco.set_mjcb_control(callback)
    try:
        rows = [run_loop(p, s, cfg.x0, cfg.duration, cfg.x_ref, compiled=c).columns()
                for p, s, c in zip(plants, schemes, (True, False), strict=True)]
        assert mujoco.get_mjcb_control() is callback
        n = len(calls)
        assert n == 300 + 2  # the reference run's 300 steps and the mj_forward of each reset
        mujoco.mj_step(plants[0].model, other)
        assert len(calls) == n + 1
    finally:
        mujoco.set_mjcb_control(None)
    _equal(rows[0], rows[1])


def test_two_compiled_runs_in_threads_equal_the_sequential_run() -> None:
    cfg = RunConfig(duration=3.0, x0=ExplicitState(2.8, 0.0, 0.5, 0.0))
    _, ref, _, _ = _both(cfg)
    results: list = [None, None]

    def run(i: int) -> None:
        plant = make_plant(cfg)
        results[i] = run_loop(plant, make_scheme(cfg, plant), cfg.x0, cfg.duration, cfg.x_ref,
                              compiled=True).columns()

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        _equal(r, ref)


def test_a_stop_signal_is_taken_between_chunks_as_the_reference_takes_it() -> None:
    cfg = RunConfig(duration=2.0)
    out = []
    for compiled in (True, False):
        plant = make_plant(cfg)
        rec = Recorder()

        def progress(k: int, n: int) -> None:
            if k == 500:
                pending_signals().append(signal.SIGTERM)

        with pytest.raises(KeyboardInterrupt):
            run_loop(plant, make_scheme(cfg, plant), cfg.x0, cfg.duration, cfg.x_ref, rec, progress=progress,
                     progress_every=250, compiled=compiled)
        pending_signals().clear()
        out.append(rec.columns())
    _equal(out[0], out[1])
    assert len(out[0]["t"]) == 500


def test_automatic_choice_pays_for_loading_and_the_environment_decides(monkeypatch) -> None:
    from cartpole_mj.blocks.compiled import PAYBACK_PERIODS, compiled_enabled

    monkeypatch.delenv("CARTPOLE_MJ_COMPILED", raising=False)
    absent = "cartpole_mj.not_loaded_module"
    assert not compiled_enabled(1000, None, absent) and compiled_enabled(PAYBACK_PERIODS, None, absent)
    assert compiled_enabled(10, None, "cartpole_mj.plant.mujoco_compiled")  # loaded (imported above)
    assert compiled_enabled(10, True, absent) and not compiled_enabled(10**9, False)
    monkeypatch.setenv("CARTPOLE_MJ_COMPILED", "0")
    assert not compiled_enabled(10**9, None)
    monkeypatch.setenv("CARTPOLE_MJ_COMPILED", "1")
    assert compiled_enabled(1, None, absent)
