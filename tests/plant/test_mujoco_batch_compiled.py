"""The compiled batch (plant/mujoco_batch_compiled.py: the period of every run inside ``Batch.step``
through ``mjcb_control``) gives the batch engine's Python-loop rows and metrics bit for bit, on
held-out plants, schemes, schedules and substeps; runs MuJoCo resets are handed back to the Python
loop; wrapped plants, delays, the PI loop and several threads stay on the Python loop."""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("numba")

import cartpole_mj.compose.simulate as sim
from cartpole_mj.compose.simulate import RunConfig, make_scheme, simulate_batch
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.core.reference import StackedSchedule, parse_schedule
from cartpole_mj.plant import mujoco_batch_compiled as mbc
from cartpole_mj.plant.mujoco_batch import MuJoCoBatchPlant
from cartpole_mj.plant.sensing import SensorSpec, wrap_plant
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import Recorder
from cartpole_mj.sweep.runner import _wrap
from cartpole_mj.sweep.spec import parse_spec, scenario_config


def _setups(data: dict) -> list:
    spec = parse_spec(data, "test.toml")
    return [scenario_config(s.params, s.seed) for s in spec.scenarios()]


def _both(setups: list, monkeypatch: pytest.MonkeyPatch) -> tuple[list, list, list]:
    """The batch engine with the compiled batch and without it (the Python loop); the compiled
    batch's calls (how many runs each handed back)."""
    calls: list[int] = []
    real = mbc.run_compiled_batch

    def spy(*args):  # type: ignore[no-untyped-def]
        out = real(*args)
        calls.append(-1 if out is None else len(out[1]))
        return out

    configs = [s.config for s in setups]
    wrap = functools.partial(_wrap, setups)
    monkeypatch.setattr(mbc, "run_compiled_batch", spy)
    fast = simulate_batch(configs, wrap)
    monkeypatch.setattr(sim, "_batch_callback", lambda *a: None)
    ref = simulate_batch(configs, wrap)
    return fast, ref, calls


def _equal(fast: list, ref: list) -> None:
    assert len(fast) == len(ref)
    for a, b in zip(fast, ref, strict=True):
        assert type(a) is type(b)
        if isinstance(a, Exception):
            assert str(a) == str(b)
            continue
        ca, cb = a.trajectory.columns, b.trajectory.columns
        assert ca.keys() == cb.keys()
        for c in ca:
            assert ca[c].dtype == cb[c].dtype
            assert np.array_equal(ca[c], cb[c], equal_nan=True), (c, np.flatnonzero(ca[c] != cb[c])[:5])
        ma = {k: v for k, v in a.metrics.items() if k != "wall_time_s"}
        mb = {k: v for k, v in b.metrics.items() if k != "wall_time_s"}
        assert repr(ma) == repr(mb)
        assert a.scheme.mode == b.scheme.mode


def test_mixed_plants_gains_schedules_are_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Held-out masses, kv, hinge damping, Ebar*, both stabilisers, a reference schedule."""
    setups = _setups({
        "sweep": {"seed": 11},
        "base": {"duration": 3.0, "theta_dot0": 0.3, "x_ref": "0:0,1.3:0.15,2.2:-0.1"},
        "grid": {"stabilizer": ["pid-pbc", "lqr"], "Ebar_star": [1.2, 2.1], "theta0": [0.05, 3.0]},
        "sample": {"n": 3, "m_p": {"uniform": [0.12, 0.35]}, "kv": {"loguniform": [120.0, 700.0]},
                   "r1": {"uniform": [0.0, 0.04]}},
    })
    fast, ref, calls = _both(setups, monkeypatch)
    assert calls == [0]  # the callback served the whole batch
    _equal(fast, ref)
    modes = np.concatenate([r.trajectory["mode"] for r in fast])
    assert (modes == 0).any() and (modes == 1).any()  # both laws and the selector ran


def test_implicit_every_stabilizer_and_fixed_modes(monkeypatch: pytest.MonkeyPatch) -> None:
    setups = _setups({
        "sweep": {},
        "base": {"duration": 2.0, "theta_dot0": 2.5},
        "grid": {"scheme": ["implicit", "explicit"], "stabilizer": ["ida-pbc", "lqr", "pid-pbc"],
                 "mode": ["full", "stabilizer", "swingup"]},
    })
    fast, ref, calls = _both(setups, monkeypatch)
    assert calls == [0]
    _equal(fast, ref)


def test_substeps_and_a_2ms_period(monkeypatch: pytest.MonkeyPatch) -> None:
    """Two physics steps per period (0.5 ms timestep), another period: the callback counts substeps."""
    for base in ({"timestep": 0.0005, "control_period": 0.001}, {"control_period": 0.002}):
        setups = _setups({"sweep": {"seed": 3}, "base": {"duration": 1.5, "theta_dot0": 3.0, **base},
                          "sample": {"n": 4, "m_p": {"uniform": [0.15, 0.3]}}})
        fast, ref, calls = _both(setups, monkeypatch)
        monkeypatch.undo()
        assert calls == [0]
        _equal(fast, ref)


def test_runs_mujoco_resets_go_back_to_the_python_loop() -> None:
    """A run whose state MuJoCo resets (a huge velocity) is named; the others are the Python loop's."""
    params = [PlantParams(m_p=m) for m in (0.2, 0.25, 0.3)]
    x0 = ExplicitState(np.array([3.0, 3.0, 2.9]), np.zeros(3), np.array([0.5, 1e11, 1.0]), np.zeros(3))
    cfg = RunConfig(duration=0.4)
    ref_sched = StackedSchedule([cfg.x_ref] * 3)

    def stacked():  # type: ignore[no-untyped-def]
        from cartpole_mj.blocks.scheme import ControlScheme

        return ControlScheme.stacked([make_scheme(cfg.with_(plant_params=p)) for p in params], [0.3] * 3)

    plant = MuJoCoBatchPlant(params, cfg.control_period)
    out = mbc.run_compiled_batch(plant, stacked(), x0, cfg.duration, ref_sched)
    assert out is not None
    data, redo = out
    assert redo == [1]
    plant2 = MuJoCoBatchPlant(params, cfg.control_period)
    cols = run_loop(plant2, stacked(), x0, cfg.duration, ref_sched, Recorder(chunk=256),
                    compiled=False).columns()
    for j, name in enumerate(("t", "theta", "x_c", "theta_dot", "x_c_dot", "v", "v_bar", "force", "mode",
                              "status", "x_c_ref")):
        for run in (0, 2):
            assert np.array_equal(data[j, run], cols[name][:, run], equal_nan=True), (name, run)
    inst, inst2 = plant.instability(), plant2.instability()
    assert inst[0] == inst2[0] and inst[2] == inst2[2]


def test_handed_back_runs_are_recomputed_alike(monkeypatch: pytest.MonkeyPatch) -> None:
    """The runs the compiled batch hands back are run on the Python loop: the same results."""
    setups = _setups({"sweep": {"seed": 4}, "base": {"duration": 1.0, "theta_dot0": 3.0},
                      "sample": {"n": 6, "kv": {"uniform": [150.0, 500.0]}}})
    real = mbc.run_compiled_batch

    def hand_back(*args):  # type: ignore[no-untyped-def]
        data, _ = real(*args)
        return data, [1, 4]

    configs = [s.config for s in setups]
    wrap = functools.partial(_wrap, setups)
    ref = simulate_batch(configs, wrap, compiled=None)
    monkeypatch.setattr(mbc, "run_compiled_batch", hand_back)
    _equal(simulate_batch(configs, wrap), ref)


def test_plants_it_does_not_serve() -> None:
    cfg = RunConfig()
    schemes = [make_scheme(cfg)] * 2
    from cartpole_mj.blocks.scheme import ControlScheme

    st = ControlScheme.stacked(schemes, [0.3, 0.3])
    plain = MuJoCoBatchPlant([PlantParams()] * 2, 0.001)
    assert mbc.batch_compiled_reason(plain, st, 1) is None
    assert "thread" in mbc.batch_compiled_reason(plain, st, 2)
    sensed = wrap_plant(plain, [SensorSpec(noise_theta=0.01)] * 2, [0.0] * 2, [None] * 2, [0, 1])
    assert "wrapped" in mbc.batch_compiled_reason(sensed, st, 1)
    pi = MuJoCoBatchPlant([PlantParams(inner_loop="pi", ki=5.0)] * 2, 0.001)
    assert "PI" in mbc.batch_compiled_reason(pi, st, 1)
    assert "compiled" in mbc.batch_compiled_reason(plain, ControlScheme.stacked(schemes, [0.3, 0.3],
                                                                                compiled=False), 1)


def test_sensing_batch_still_equal_without_the_callback(monkeypatch: pytest.MonkeyPatch) -> None:
    """A batch with sensors / delay runs the Python loop (the callback is not asked)."""
    setups = _setups({"sweep": {"seed": 9},
                      "base": {"duration": 1.0, "mode": "stabilizer", "theta0": 0.15},
                      "grid": {"noise_theta": [0.0, 0.002], "delay_ms": [0.0, 3.0]}})
    fast, ref, calls = _both(setups, monkeypatch)
    assert calls == []
    _equal(fast, ref)


def test_schedule_lookup_matches_schedule_call() -> None:
    """The callback's reference lookup is ``Schedule.__call__`` at every period (ties included)."""
    sched = parse_schedule("0:0,0.25:0.1,0.5:-0.2")
    cfg = RunConfig(duration=0.8, x_ref=sched, mode="stabilizer", x0=ExplicitState(0.1, 0.0, 0.0, 0.0))
    from cartpole_mj.blocks.scheme import ControlScheme

    plant = MuJoCoBatchPlant([PlantParams()] * 2, cfg.control_period)
    st = ControlScheme.stacked([make_scheme(cfg)] * 2, [0.3, 0.3])
    x0 = ExplicitState(*(np.full(2, v) for v in cfg.x0))
    data, redo = mbc.run_compiled_batch(plant, st, x0, cfg.duration, StackedSchedule([sched, sched]))
    assert redo == []
    expect = [sched(float(t)) for t in data[0, 0]]
    assert np.array_equal(data[10, 0], expect) and np.array_equal(data[10, 1], expect)


def test_a_pending_stop_signal_ends_the_batch_between_calls(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stop signal recorded during a ``Batch.step`` call is raised before the next call."""
    import signal

    from cartpole_mj.blocks.scheme import ControlScheme
    from cartpole_mj.core.stopsignals import pending_signals

    cfg = RunConfig(duration=0.2)
    plant = MuJoCoBatchPlant([PlantParams()] * 2, cfg.control_period)
    st = ControlScheme.stacked([make_scheme(cfg)] * 2, [0.3, 0.3])
    x0 = ExplicitState(*(np.full(2, v) for v in cfg.x0))
    monkeypatch.setattr(mbc, "chunk_periods", lambda b: 50)
    batch = plant.batch
    real = type(batch).step
    calls = []

    def step(self, *a, **k):  # type: ignore[no-untyped-def]
        calls.append(k.get("nstep"))
        real(self, *a, **k)
        pending_signals().append(signal.SIGTERM)

    monkeypatch.setattr(type(batch), "step", step)
    try:
        with pytest.raises(KeyboardInterrupt):
            mbc.run_compiled_batch(plant, st, x0, cfg.duration, StackedSchedule([cfg.x_ref] * 2))
    finally:
        pending_signals().clear()
    assert calls == [50]
    assert 2 <= mbc.chunk_periods(10**9) <= mbc.chunk_periods(1) <= 1024


def test_the_run_index_slot_leaves_the_physics_bit_for_bit() -> None:
    """The batch's shared model carries one userdata slot (the run index): every run's physics is still
    ``mj_step`` on its own compiled model, bit for bit (held-out masses, kv, damping; random commands)."""
    import mujoco

    from cartpole_mj.plant.mujoco_batch import cached_model

    ps = [PlantParams(m_p=0.1 + 0.05 * i, kv=200.0 + 50.0 * i, r1=0.01 * i) for i in range(5)]
    b = MuJoCoBatchPlant(ps, 0.001).batch
    assert b.model.nuserdata == 1 and cached_model(ps[0]).nuserdata == 0
    q, v, c = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
    b.reset()
    q[:, 1], v[:, 1] = 3.0, 1.0
    runs = []
    for p in ps:
        m = cached_model(p)
        d = mujoco.MjData(m)
        d.qpos[1], d.qvel[1] = 3.0, 1.0
        runs.append((m, d))
    rng = np.random.default_rng(0)
    for _ in range(1500):
        u = rng.uniform(-2.0, 2.0, len(ps))
        c[:, 0] = u
        b.step(nstep=1)
        for i, (m, d) in enumerate(runs):
            d.ctrl[0] = u[i]
            mujoco.mj_step(m, d)
    for i, (_, d) in enumerate(runs):
        assert np.array_equal(q[i], d.qpos) and np.array_equal(v[i], d.qvel)
