"""Basin estimation (issue 10): certified levels hold on fresh samples and shrink when they must."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.compose.basin import (
    BasinEstimate,
    _draw,
    estimate_basin,
    quadratic_form,
    singular_angle,
    theta_max_for,
)
from cartpole_mj.compose.registry import DesignSpec, make_stabilizer
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.params import ParameterError, Physical, PlantParams
from cartpole_mj.core.reference import Schedule


@pytest.fixture(scope="module")
def lqr_snf() -> BasinEstimate:
    return estimate_basin("lqr", "snf", samples=96, seed=3, duration=5.0)


def test_singular_angles_from_the_gains():
    spec = DesignSpec()
    assert math.degrees(singular_angle(make_stabilizer("pid-pbc", spec))) == pytest.approx(29.34, abs=0.01)
    assert math.degrees(singular_angle(make_stabilizer("ida-pbc", spec))) == pytest.approx(29.34, abs=0.01)
    assert singular_angle(make_stabilizer("lqr", spec)) is None
    assert theta_max_for(make_stabilizer("pid-pbc", spec)) < singular_angle(make_stabilizer("pid-pbc", spec))


def test_quadratic_form_matches_numpy():
    P = np.array(DesignSpec().lqr().P)
    e = np.array([0.1, -0.2, 0.3, 0.05])
    assert quadratic_form(P, tuple(e)) == pytest.approx(float(e @ P @ e), rel=1e-12)


def test_estimate_is_deterministic_and_consistent(lqr_snf):
    again = estimate_basin("lqr", "snf", samples=96, seed=3, duration=5.0)
    assert again.level == lqr_snf.level and again.samples == lqr_snf.samples
    s = {k: np.array(v) for k, v in lqr_snf.samples.items()}
    inside = (s["V"] < lqr_snf.level) & (np.abs(s["theta"]) < lqr_snf.theta_max)
    assert inside.sum() > 10 and np.all(s["converged"][inside] == 1.0)
    assert lqr_snf.certified == pytest.approx(lqr_snf.margin * lqr_snf.level)
    inner = (s["V"] <= lqr_snf.certified) & (np.abs(s["theta"]) < lqr_snf.theta_max)
    # the exit level is the largest e'Pe the runs from inside the certified set reach on their way
    assert lqr_snf.exit_level == pytest.approx(float(np.max(s["peak_quadratic"][inner])))
    assert lqr_snf.exit_level >= float(np.max(s["V"][inner]))
    assert lqr_snf.n_converged < lqr_snf.n_samples  # the sampled range reaches beyond the basin


def test_fresh_samples_inside_the_certified_level_converge_on_the_reference_plant(lqr_snf):
    """New seed, other code path: simulate() on SNFPlant from states with V <= certified."""
    P = np.array(lqr_snf.P)
    rng = np.random.Generator(np.random.PCG64(12345))
    e, ref = _draw(P, 40, lqr_snf.certified, 0.3, rng)
    keep = np.flatnonzero(np.abs(e[:, 0]) < lqr_snf.theta_max)[:6]
    assert keep.size == 6
    for i in keep:
        x0 = (e[i, 0], e[i, 1] + ref[i], e[i, 2], e[i, 3])
        cfg = RunConfig(stabilizer="lqr", mode="stabilizer", plant="snf", x0=x0, duration=8.0,
                        x_ref=Schedule((0.0,), (float(ref[i]),)))
        m = simulate(cfg).metrics
        assert m["stabilized"], (x0, ref[i])


def test_level_shrinks_with_an_actuation_delay(lqr_snf):
    # LQR on the SNF keeps its level up to about 60 ms; at 100 ms the loop breaks (as study 3 shows)
    late = estimate_basin("lqr", "snf", samples=96, seed=3, duration=5.0, delay_ms=100.0)
    assert late.level < 0.5 * lqr_snf.level and late.n_converged < lqr_snf.n_converged


def test_level_shrinks_with_a_soft_inner_loop_on_mujoco():
    nominal = Physical()
    stiff = estimate_basin("lqr", "mujoco", plant_params=PlantParams(kv=325.0), nominal=nominal,
                           samples=32, seed=4, duration=4.0)
    # tau = (m_c + m_p) / kv = 0.2 s: the velocity loop no longer approximates the SNF's integrator
    soft = estimate_basin("lqr", "mujoco", plant_params=PlantParams(kv=6.0), nominal=nominal,
                          samples=32, seed=4, duration=4.0)
    assert soft.level < 0.5 * stiff.level and soft.n_converged < stiff.n_converged
    assert stiff.plant_params["kv"] == 325.0


def test_bad_arguments_name_the_field():
    with pytest.raises(ParameterError, match="plant"):
        estimate_basin("lqr", "rig")
    with pytest.raises(ParameterError, match="margin"):
        estimate_basin("lqr", margin=1.5)
    with pytest.raises(ParameterError, match="delay_ms"):
        estimate_basin("lqr", samples=4, delay_ms=0.5)
    with pytest.raises(ParameterError, match="stabilizer"):
        estimate_basin("pid", samples=4)


def test_an_estimate_survives_its_json_form_exactly(lqr_snf):
    import json

    again = BasinEstimate.from_dict(json.loads(json.dumps(lqr_snf.to_dict())))
    assert again == lqr_snf and again.samples == lqr_snf.samples
    assert isinstance(again.P, tuple) and all(isinstance(row, tuple) for row in again.P)


def test_no_sample_inside_the_angle_bound_is_one_error_naming_samples():
    """One sample drawn outside |theta| < theta_max (every retry): no level exists; one clear error."""
    with pytest.raises(ParameterError, match="samples"):
        estimate_basin("lqr", "snf", samples=1, duration=1.0)
