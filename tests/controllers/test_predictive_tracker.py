"""The predictive TVLQR tracker of plans on PI-loop and delayed plants (issue 23, item 3).

Tested
------
* the estimate of the extended state (integrator copy, delay line, PI integral from positions and
  the law's own commands) equals the knot model's state of the period the delayed sensors report,
  on the MuJoCo plant with a PI loop, actuation and measurement delay (closed loop through the
  scheme's integrator, with feedback active);
* the law is ``v_nom - G dz_j - H dv`` on that estimate, then the hold; ``reset`` repeats a run;
* with no PI, no delay and ``G = K`` it is the plain TVLQR with ``v_bar`` from the integrator;
* bad shapes and non-finite plans are refused, arrays are refused (floats only).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits, Integrator
from cartpole_mj.controllers.trajectory_tracking import PredictiveTracker
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.design.knot_model import knot_model_for
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant

TS = 0.001
PLANT = PlantParams(inner_loop="pi", ki=8000.0, actuation_delay=0.003, measurement_delay=0.002,
                    force_limit=8.0)


def _layout(km, m: int) -> dict:
    return {"nz": km.nz, "i_s": km.i_s, "i_b": km.i_b, "n_act": km.n_act, "substeps": km.substeps,
            "m": m, "windup": km.windup, "timestep": PLANT.timestep, "v_max": PLANT.velocity_limit,
            "a_max": PLANT.acceleration_limit}


def _plan(km, x0, n: int, rng: np.random.Generator):
    """A nominal open-loop trajectory on the knot model and random small gains."""
    z = km.initial(x0)
    zs, vs = [z], []
    for k in range(n):
        v = 25.0 * math.sin(2 * math.pi * 2.0 * k * TS)
        z = km.knot(z, v)[0]
        zs.append(z)
        vs.append(v)
    m = km.measurement_periods
    G = rng.normal(0.0, 0.5, (n, km.nz))
    H = rng.normal(0.0, 0.5, (n, m))
    return np.array(zs), np.array(vs), G, H, rng.normal(0.0, 0.5, km.nz), rng.normal(0.0, 0.5, m)


def test_the_estimate_is_the_knot_state_the_delayed_sensors_report() -> None:
    km = knot_model_for(PLANT, TS)
    x0 = (math.pi, 0.0, 0.2, 0.0)
    zs, vs, G, H, Gh, Hh = _plan(km, x0, 300, np.random.default_rng(3))
    law = PredictiveTracker(zs, vs, G, H, Gh, Hh, _layout(km, km.measurement_periods), TS)
    plant = MuJoCoPlant(PLANT, TS)
    meas = plant.reset(ExplicitState(*x0))
    integ = Integrator(TS, CommandLimits(PLANT.velocity_limit, PLANT.acceleration_limit), x0[3])
    z = km.initial(x0)  # the knot model driven by what the scheme's integrator integrated
    history = [z]
    for k in range(400):  # the plan (300) and the hold
        j, est = law.estimated_state(tuple(meas.x))
        assert j == max(k - km.measurement_periods, 0)
        assert np.allclose(est, history[j], rtol=0, atol=1e-12), k
        v, _ = law(tuple(meas.x), 0.0)
        used, cmd, _ = integ.step(v)
        meas = plant.step(cmd, used)
        z = km.knot(z, used)[0]
        history.append(z)
    assert np.any([abs(z[km.i_s]) >= km.windup for z in history])  # the clamp was exercised


def test_the_command_is_the_predictive_law_then_the_hold() -> None:
    km = knot_model_for(PLANT, TS)
    x0 = (math.pi, 0.0, 0.0, 0.0)
    n = 50
    zs, vs, G, H, Gh, Hh = _plan(km, x0, n, np.random.default_rng(4))
    law = PredictiveTracker(zs, vs, G, H, Gh, Hh, _layout(km, 2), TS)
    rng = np.random.default_rng(5)
    outs, dvs = [], []
    integ = Integrator(TS, CommandLimits(PLANT.velocity_limit, PLANT.acceleration_limit), 0.0)
    for k in range(n + 10):
        x = tuple(float(c) for c in rng.normal(0.0, 0.3, 4))
        j, est = law.estimated_state(x)
        ref = zs[j] if k < n else km.upright(0.1)
        e = np.array(est) - ref
        e[0] = math.remainder(e[0], 2 * math.pi)
        g, h = (G[k], H[k]) if k < n else (Gh, Hh)
        expect = (vs[k] if k < n else 0.0) - g @ e
        for t in range(2):
            i = k - 2 + t
            if i >= 0:
                expect -= h[t] * (dvs[i] if k < n else dvs[i] + (vs[i] if i < n else 0.0))
        v, status = law(x, 0.1)
        assert status == 0 and v == pytest.approx(expect, rel=1e-12, abs=1e-12)
        used = integ.step(v)[0]
        dvs.append(used - (vs[k] if k < n else 0.0))
        outs.append(v)
    law.reset()
    rng = np.random.default_rng(5)
    again = [law(tuple(float(c) for c in rng.normal(0.0, 0.3, 4)), 0.1)[0] for _ in range(n + 10)]
    assert again == outs


def test_without_pi_and_delays_it_is_tvlqr_with_the_integrator_copy() -> None:
    km = knot_model_for(PlantParams(actuation_delay=0.001), TS)
    layout = {**_layout(km, 0), "nz": 5, "i_s": -1, "i_b": 5, "n_act": 0, "windup": 0.0}
    n = 20
    zs = np.zeros((n + 1, 5))
    K = np.tile([1.0, 2.0, 3.0, 4.0, 5.0], (n, 1))
    law = PredictiveTracker(zs, np.zeros(n), K, np.zeros((n, 0)), K[0], np.zeros(0), layout, TS)
    vb = 0.0
    for _ in range(n):
        x = (0.1, 0.2, 0.3, 0.4)
        v, _ = law(x, 0.0)
        assert v == pytest.approx(-(0.1 + 0.4 + 0.9 + 1.6 + 5.0 * vb))
        vb += TS * max(-30.0, min(30.0, v))


def test_bad_plans_are_refused() -> None:
    km = knot_model_for(PLANT, TS)
    zs, vs, G, H, Gh, Hh = _plan(km, (math.pi, 0, 0, 0), 10, np.random.default_rng(0))
    lay = _layout(km, km.measurement_periods)
    with pytest.raises(ValueError, match="shapes"):
        PredictiveTracker(zs[:, :5], vs, G, H, Gh, Hh, lay, TS)
    bad = G.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        PredictiveTracker(zs, vs, bad, H, Gh, Hh, lay, TS)
    law = PredictiveTracker(zs, vs, G, H, Gh, Hh, lay, TS)
    with pytest.raises(TypeError, match="floats"):
        law((np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)), 0.0)


def test_idle_periods_keep_the_clock_and_the_estimate() -> None:
    """While the stabiliser is active the scheme reports the integrated input (``idle``): when the
    selector hands back, the law is at the right sample with the same estimate as a law that was
    active throughout (with the same inputs integrated)."""
    km = knot_model_for(PLANT, TS)
    x0 = (math.pi, 0.0, 0.0, 0.0)
    zs, vs, G, H, Gh, Hh = _plan(km, x0, 60, np.random.default_rng(6))
    active = PredictiveTracker(zs, vs, G, H, Gh, Hh, _layout(km, km.measurement_periods), TS)
    idle = PredictiveTracker(zs, vs, G, H, Gh, Hh, _layout(km, km.measurement_periods), TS)
    integ = Integrator(TS, CommandLimits(PLANT.velocity_limit, PLANT.acceleration_limit), 0.0)
    rng = np.random.default_rng(7)
    for k in range(80):
        x = tuple(float(c) for c in rng.normal(0.0, 0.3, 4))
        v_a, _ = active(x, 0.0)
        if 20 <= k < 50:  # another law commands; the scheme integrates the active law's v here
            used, cmd, _ = integ.step(v_a)
            idle.idle(x, used, cmd)
        else:
            v_i, _ = idle(x, 0.0)
            assert v_i == pytest.approx(v_a, rel=1e-12, abs=1e-12) and idle.k == active.k
            integ.step(v_i)
    assert idle.k == active.k == 80


def test_the_scheme_reports_idle_periods_to_the_tracker() -> None:
    from cartpole_mj.blocks.scheme import ControlScheme
    from cartpole_mj.blocks.selector import MODE_STABILIZE, MODE_SWINGUP

    km = knot_model_for(PLANT, TS)
    zs, vs, G, H, Gh, Hh = _plan(km, (math.pi, 0.0, 0.0, 0.0), 40, np.random.default_rng(8))
    law = PredictiveTracker(zs, vs, G, H, Gh, Hh, _layout(km, km.measurement_periods), TS)
    calls = []

    def stabiliser(x, x_c_ref):
        calls.append(x)
        return 1.5, 0

    ticks = iter(range(100))

    def selector(mode, x, x_c_ref):
        return MODE_STABILIZE if 10 <= next(ticks) < 25 else MODE_SWINGUP

    limits = CommandLimits(PLANT.velocity_limit, PLANT.acceleration_limit)
    sch = ControlScheme(law, stabiliser, selector, TS, limits, 0.484)
    sch.reset(0.0)
    x = ExplicitState(math.pi, 0.0, 0.0, 0.0)
    for _ in range(30):
        sch.step(x, 0.0)
    assert len(calls) == 15 and law.k == 30  # the clock ran through the stabiliser's periods
    assert law._vb == pytest.approx(sch.integrator.v_bar, abs=1e-12)  # and the integrator copy
