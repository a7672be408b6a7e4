"""The default full explicit scheme (Fig. 4.13-4.14) on MuJoCo and the SNF; trajectories on disk."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj import ParameterError, RunConfig, Schedule, simulate
from cartpole_mj.simulation.trajectory import DERIVED, RECORDED, Trajectory


@pytest.fixture(scope="module")
def default_run():
    return simulate()


def test_default_scheme_swings_up_and_stabilizes_on_mujoco(default_run) -> None:
    m = default_run.metrics
    assert m["stabilized"] is True
    assert m["switch_time"] is not None and 5.0 < m["switch_time"] < 30.0
    assert m["n_switches_to_swingup"] == 0
    T = default_run.trajectory
    after = T["t"] > m["switch_time"]
    assert np.all(T["mode"][after] == 1)
    assert np.max(np.abs(T["theta_wrapped"][after])) < math.radians(30)
    assert abs(m["final_theta_wrapped"]) < 1e-3 and abs(m["final_x_c_error"]) < 1e-3


def test_commands_are_finite_and_within_limits(default_run) -> None:
    T = default_run.trajectory
    p = RunConfig().plant_params
    cmd = T["v_bar"][:-1]
    assert np.all(np.isfinite(cmd)) and np.max(np.abs(cmd)) <= p.velocity_limit
    assert np.max(np.abs(T["v"][:-1])) <= p.acceleration_limit
    assert np.max(np.abs(T["force"][:-1])) <= p.force_limit + 1e-9
    assert np.max(np.abs(T["x_c"])) < p.track_half_length


def test_trajectory_has_every_column_and_consistent_energies(default_run) -> None:
    T = default_run.trajectory
    for name in RECORDED + DERIVED:
        assert name in T.columns and len(T[name]) == len(T)
    assert len(T) == round(30.0 / 0.001) + 1
    np.testing.assert_allclose(np.diff(T["t"]), 0.001, atol=1e-12)
    # hanging at rest: E = Ebar = -2 g l (plus the small initial kinetic energy)
    assert T["E"][0] == pytest.approx(-2 * 9.81 * 0.484, abs=1e-4)
    # upright at rest at the end: both energies and the stabiliser's Hd vanish
    assert abs(T["E"][-1]) < 1e-6 and abs(T["Ebar"][-1]) < 1e-6 and abs(T["Hd"][-1]) < 1e-6


def test_snf_full_scheme_switches_and_stabilizes() -> None:
    r = simulate(RunConfig(plant="snf"))
    assert r.metrics["stabilized"]
    assert r.metrics["switch_time"] == pytest.approx(8.56, abs=0.05)  # measured; thesis sim: 12.1 s


@pytest.mark.parametrize("suffix", [".parquet", ".npz"])
def test_trajectory_round_trip(tmp_path, suffix: str) -> None:
    r = simulate(RunConfig(duration=0.5))
    path = r.trajectory.save(tmp_path / f"traj{suffix}")
    back = Trajectory.load(path)
    assert back.meta["config"]["scheme"] == "explicit"
    for name, col in r.trajectory.columns.items():
        np.testing.assert_array_equal(back[name], col)


def test_bad_config_names_the_field() -> None:
    with pytest.raises(ParameterError, match="duration"):
        RunConfig(duration=-1.0)
    with pytest.raises(ParameterError, match="x_ref"):
        RunConfig(x_ref=Schedule.constant(5.0))
    with pytest.raises(ParameterError, match="scheme"):
        simulate(RunConfig(scheme="nonsense", duration=0.01))
    with pytest.raises(ParameterError, match="stabilizer"):
        simulate(RunConfig(stabilizer="nonsense", duration=0.01))


def test_streaming_only_recorder_is_refused_with_a_clear_error() -> None:
    from cartpole_mj.simulation.trajectory import Recorder

    with pytest.raises(ParameterError, match="recorder"):
        simulate(RunConfig(duration=0.01), recorder=Recorder(keep=False))


def test_safety_envelope_changes_nothing_when_nothing_trips(default_run) -> None:
    guarded = simulate(RunConfig(), safety=True)
    assert guarded.metrics["safety"]["fault"] is None
    for name in ("theta", "x_c", "v_bar", "mode"):
        np.testing.assert_array_equal(guarded.trajectory[name], default_run.trajectory[name])


def test_snf_cart_velocity_respects_the_velocity_limit() -> None:
    """The ideal plant integrates the saturated rate, so x_c_dot never exceeds the velocity limit."""
    from cartpole_mj import PlantParams

    r = simulate(RunConfig(plant="snf", plant_params=PlantParams(velocity_limit=1.0), duration=15.0))
    T = r.trajectory
    assert np.max(np.abs(T["x_c_dot"])) <= 1.0 + 1e-9
    assert r.metrics["events"]["velocity_limit"] > 0
    assert r.metrics["max_abs_force"] is None  # the SNF has no force


def test_mujoco_instability_is_an_error_not_a_result() -> None:
    """A model MuJoCo cannot integrate (stiff loop, huge step, tiny masses) is reset by MuJoCo; the run
    must fail instead of reporting numbers from the reset plant."""
    from cartpole_mj import PlantParams
    from cartpole_mj.compose.simulate import SimulationError

    params = PlantParams(kv=1e7, timestep=0.01, m_c=0.001, m_p=0.001)
    with pytest.raises(SimulationError, match="reset the simulation"):
        simulate(RunConfig(plant_params=params, control_period=0.01, duration=2.0))
