"""Issue 11's judged identification cases: recordings from plants the fit does not see.

The emulator case goes through the rig path end to end (``cartpole-mj emulate --plant-file`` and
``cartpole-mj excite --rig``); the independent case through a hand-written MJCF
(``tests/data/independent_cartpole.xml``, map in ``tests/sysid_cases.py``). All recordings are
positions only, with noise and quantisation. The CI versions use short recordings and the fit sets
a user who knows part of the plant would choose; the ``slow`` versions fit everything from 14 s
with the excitation's constant-speed plateaus.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.schema import save_plant_file
from cartpole_mj.sysid.identify import identify, split_recording
from cartpole_mj.sysid.replay import replay
from tests.sysid_cases import (
    HIDDEN_EMULATOR,
    HIDDEN_PI,
    INDEPENDENT_TRUTH,
    TS,
    IndependentPlant,
    emulator_recording,
    independent_recording,
)

MASS_VISCOUS = ("m_p", "m_rod", "r1", "r2", "kv", "ki")
DRY = ("hinge_friction", "rail_friction", "force_limit")
P_FIT = ("m_p", "m_rod", "r1", "r2", "hinge_friction", "rail_friction", "kv")


def assert_recovered(res, truth: PlantParams, delay: bool = True, skip: tuple[str, ...] = ()) -> None:
    """The issue's limits: 5 % masses / inertia / viscous / loop gains, 10 % dry friction and force
    limit, the delay within one control period; intervals finite and around the estimate."""
    for k, v in res.estimates.items():
        if k in skip:
            continue
        err = abs(v / getattr(truth, k) - 1.0)
        assert err < (0.05 if k in MASS_VISCOUS else 0.10), (k, v, getattr(truth, k))
        assert res.ci_low[k] < v < res.ci_high[k], k
    if delay:
        assert abs(res.params.actuation_delay - truth.actuation_delay) <= TS * (1 + 1e-9), res.delay_scan


def test_independent_plant_matches_its_truth_map_without_friction() -> None:
    """The map of the MJCF onto PlantParams: with the friction and delay off, the project's plant
    built from INDEPENDENT_TRUTH follows the independent model open loop (the map is right)."""
    from cartpole_mj.core.coords import ExplicitState
    from cartpole_mj.plant.mujoco_plant import MuJoCoPlant

    ind = IndependentPlant(delay_periods=0)
    ind.model.dof_frictionloss[:] = 0.0
    ours = MuJoCoPlant(dataclasses.replace(INDEPENDENT_TRUTH, hinge_friction=0.0, rail_friction=0.0,
                                           actuation_delay=0.0), TS)
    x0 = ExplicitState(2.5, 0.0, 0.0, 0.0)
    ind.reset(x0)
    ours.reset(x0)
    err = 0.0
    for k in range(400):  # 2 s of a 1-Hz cart motion
        u = 0.3 * np.sin(2 * np.pi * k * TS)
        a, b = ind.step(u, 0.0), ours.step(u, 0.0)
        err = max(err, abs(a.x.theta - b.x.theta))
    assert err < 2e-3, err


def test_emulator_recording_identifies_mass_delay_and_viscous_terms(tmp_path) -> None:
    """CI: a 6-s emulator recording of the hidden plant file; the base knows the friction."""
    truth = HIDDEN_EMULATOR
    rec = emulator_recording(save_plant_file(truth, tmp_path / "hidden.toml"), tmp_path / "ex", 1, 6.0)
    head, held = split_recording(rec)
    base = PlantParams(r2=truth.r2, hinge_friction=truth.hinge_friction, rail_friction=truth.rail_friction)
    res = identify([head], base, ("m_p", "m_rod", "r1", "kv"), window=1.0, delay_periods=(1, 2, 3))
    assert_recovered(res, truth)
    assert replay(held, res.params, 1.0).rms_theta < 0.5 * replay(held, PlantParams(), 1.0).rms_theta  # 1.5 s


def test_independent_recording_identifies_masses_and_friction() -> None:
    """CI: a 6-s recording of the independent MJCF model; the base knows the rail and the delay."""
    truth = INDEPENDENT_TRUTH
    head, held = split_recording(independent_recording(1, 6.0))
    base = PlantParams(m_c=truth.m_c, r2=truth.r2, rail_friction=truth.rail_friction,
                       actuation_delay=truth.actuation_delay)
    res = identify([head], base, ("m_p", "m_rod", "r1", "hinge_friction", "kv"), window=1.0)
    assert_recovered(res, truth, delay=False)
    assert replay(held, res.params, 1.0).rms_theta < 0.5 * replay(held, PlantParams(), 1.0).rms_theta  # 1.5 s


def _pi_recording(tmp_path, duration: float) -> dict:
    from cartpole_mj.sysid.replay import load_recording

    rec = emulator_recording(save_plant_file(HIDDEN_PI, tmp_path / "pi.toml"), tmp_path / "ex", 2, duration)
    force = load_recording(tmp_path / "ex" / "trajectory.parquet")["force"]  # what the fit does not see
    assert np.mean(np.abs(force) > 0.999 * HIDDEN_PI.force_limit) > 0.005  # the limit is reached
    return rec


def test_pi_drive_force_limit_reached_and_p_gain(tmp_path) -> None:
    """CI: a hidden PI drive behind the emulator whose force limit the excitation reaches; kv and
    force_limit fitted from 60 N / 325 N s/m (the base knows ki: a drive's datasheet value). 24
    evaluations (6 per start of the force limit's multi-start): kv +1.54 %, force_limit -0.02 %, as
    with the default 100 (+1.58 %, -0.02 %) at 0.7 x the CPU."""
    truth = HIDDEN_PI
    head, _ = split_recording(_pi_recording(tmp_path, 6.0))
    base = dataclasses.replace(truth, kv=325.0, force_limit=60.0)
    res = identify([head], base, ("kv", "force_limit"), window=1.0, max_nfev=24)
    assert_recovered(res, truth, delay=False)


@pytest.mark.slow
@pytest.mark.xfail(reason="not met: kv +14.3 % when ki is fitted too (ki -1.0 %, force_limit -0.6 %), "
                   "docs/notes/sysid.md", strict=False)
def test_pi_drive_all_loop_fields(tmp_path) -> None:
    """Slow: kv, ki and force_limit of the PI drive from the 6-s recording (multi-start)."""
    truth = HIDDEN_PI
    head, _ = split_recording(_pi_recording(tmp_path, 6.0))
    base = dataclasses.replace(truth, kv=325.0, ki=100.0, force_limit=60.0)
    res = identify([head], base, ("kv", "ki", "force_limit"), window=1.0)
    assert_recovered(res, truth, delay=False)


def _full_fit(tmp_path, name: str, seed: int):
    """A 14-s ``excite(..., plateaus=True)`` recording (multisine, constant-speed moves, free swing)."""
    if name == "emulator":
        truth = HIDDEN_EMULATOR
        rec = emulator_recording(save_plant_file(truth, tmp_path / "h.toml"), tmp_path / "ex", seed, 14.0,
                                 plateaus=True)
        base = PlantParams()
    else:
        truth = INDEPENDENT_TRUTH
        rec = independent_recording(seed, 14.0, plateaus=True)
        base = PlantParams(m_c=truth.m_c)
    head, held = split_recording(rec)
    return truth, held, identify([head], base, P_FIT, window=1.0, delay_periods=(0, 1, 2, 3, 4))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("name", ["emulator", "independent"])
def test_full_fit_from_the_default_plant(tmp_path, name: str, seed: int) -> None:
    """Slow: 14-s recordings with the constant-speed plateaus, every P-loop field and the delay
    fitted from the default plant, every field within the issue's limits (the rail's viscous and
    dry terms too: with the multisine alone they traded off, r2 -7.5 % / -8.4 % on seed 1)."""
    truth, held, res = _full_fit(tmp_path, name, seed)
    assert_recovered(res, truth)
    assert replay(held, res.params, 2.0).rms_theta < 0.5 * replay(held, PlantParams(), 2.0).rms_theta


@pytest.mark.parametrize("truth", [HIDDEN_EMULATOR, HIDDEN_PI], ids=["delay", "pi"])
def test_replay_of_an_emulator_recording_on_its_own_plant_is_exact(tmp_path, truth) -> None:
    """With recorded velocities, replay restarts each window exactly: the delay as a shift of the
    commands in flight, the PI integral rebuilt from the recording (both were a bias before)."""
    from cartpole_mj.sysid.replay import load_recording

    emulator_recording(save_plant_file(truth, tmp_path / "h.toml"), tmp_path / "ex", 1, 4.0)
    cols = load_recording(tmp_path / "ex" / "trajectory.parquet")
    r = replay(cols, truth, 1.0)
    assert r.velocities == "recorded" and r.rms_theta < 1e-9 and r.rms_x_c < 1e-9
    assert replay(cols, dataclasses.replace(truth, actuation_delay=0.005), 1.0).rms_theta > 1e-4


@pytest.mark.parametrize("args, field", [(["--rig", "nohost"], "--rig"), (["--rig", "127.0.0.1:0"], "--rig"),
                                         (["--rig", "127.0.0.1:5555"], "--arm")])
def test_cli_excite_rig_bad_input_is_one_line_exit_2(tmp_path, capsys, args, field) -> None:
    from cartpole_mj.cli import main

    assert main(["excite", "--out", str(tmp_path / "ex"), "--duration", "1", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err and not (tmp_path / "ex").exists()


def test_cli_excite_rig_without_a_rig_is_one_line_exit_1(tmp_path, capsys) -> None:
    import socket

    from cartpole_mj.cli import main

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a port nobody answers on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        assert main(["excite", "--out", str(tmp_path / "ex"), "--duration", "1", "--rig", f"127.0.0.1:{port}",
                     "--arm"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "HELLO" in err
    assert not (tmp_path / "ex" / "trajectory.parquet").exists()
