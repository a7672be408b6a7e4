"""The compiled period (blocks/compiled.py, blocks/_kernels.py) equals the pure-Python reference bit
for bit: every compiled law, selector, the integrator and the estimator on held-out gains, plants
and states (hypothesis), and whole schemes stepped over many periods."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytest.importorskip("numba")

from cartpole_mj.blocks import compiled as cp
from cartpole_mj.blocks.estimator import StateObserver
from cartpole_mj.blocks.integrator import CommandLimits, Integrator
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import BasinSelector, Selector
from cartpole_mj.controllers.energy_pumping import (
    EnergyPumpingSwingUp,
    ImplicitEnergyPumpingSwingUp,
)
from cartpole_mj.controllers.ida_pbc import IDAPBC, IDAPBCGains
from cartpole_mj.controllers.implicit_swingup import ImplicitSwingUp
from cartpole_mj.controllers.lqr import LQR
from cartpole_mj.controllers.pid_pbc import PIDPBC
from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.coords import ExplicitState, coordinate_map_for
from cartpole_mj.core.params import (
    EnergyPumpingGains,
    Physical,
    PIDPBCGains,
    SelectorThresholds,
    SwingUpGains,
)

K = cp.kernels()
SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

finite = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.one_of(st.floats(-50.0, 50.0), st.sampled_from([math.pi, -math.pi, 0.0, 2 * math.pi,
                                                           0.5 * math.pi, 1e6, -3 * math.pi]))
rate = st.one_of(st.floats(-30.0, 30.0), st.just(0.0))
pos = st.floats(-2.0, 2.0)
state = st.tuples(angle, pos, rate, st.floats(-5.0, 5.0))
length = st.floats(0.05, 2.0)
gravity = st.floats(1.0, 20.0)


@st.composite
def physical(draw):  # type: ignore[no-untyped-def]
    return Physical(l=draw(length), g=draw(gravity), r1=draw(st.floats(0.0, 0.5)))


@st.composite
def swingup_gains(draw):  # type: ignore[no-untyped-def]
    return SwingUpGains(kc=draw(st.floats(1.01, 5.0)), kE=draw(st.floats(0.01, 10.0)),
                        kx=draw(st.floats(0.01, 300.0)), KV=draw(st.floats(0.01, 100.0)),
                        K_Delta=draw(st.floats(0.0, 10.0)), ky=draw(st.floats(0.0, 10.0)),
                        Ebar_star=draw(st.floats(0.0, 5.0)), d_min=draw(st.floats(1e-3, 5.0)))


@st.composite
def laws(draw):  # type: ignore[no-untyped-def]
    kind = draw(st.sampled_from(["swingup", "implicit-swingup", "pid", "lqr", "ida", "pump", "ipump"]))
    ph = draw(physical())
    if kind == "swingup":
        return ExplicitSwingUp(draw(swingup_gains()), ph)
    if kind == "implicit-swingup":
        return ImplicitSwingUp(draw(swingup_gains()), ph)
    if kind == "pid":
        return PIDPBC(PIDPBCGains(KP=draw(st.floats(-50, 50)), KI=draw(st.floats(-50, 50)),
                                  KD=draw(st.floats(-10, 10)), ke=draw(st.floats(-5, 5)),
                                  ka=draw(st.floats(-5, 5)), ku=draw(st.floats(-5, 5))), ph,
                      k_min_rel=draw(st.floats(1e-3, 0.5)))
    if kind == "lqr":
        return LQR(tuple(draw(st.floats(-200, 200)) for _ in range(4)))  # type: ignore[arg-type]
    if kind == "ida":
        a1, a2, dx = draw(st.floats(0.1, 20)), draw(st.floats(0.1, 20)), draw(st.floats(-20, -0.1))
        gains = IDAPBCGains(a1, a2, dx, Kpsi=draw(st.floats(0.01, 50)), k=draw(st.floats(0.01, 10)))
        return IDAPBC(gains, ph, den_min_rel=draw(st.floats(1e-3, 0.5)), s_min_rel=draw(st.floats(1e-4, 0.1)))
    a_pump = draw(st.floats(1.0, 30.0))
    a_guard = draw(st.sampled_from([0.0, 5.0, 20.0]))
    x_guard = draw(st.floats(0.2, 1.0))
    gains = EnergyPumpingGains(a_pump=a_pump, k_pump=draw(st.floats(0.1, 100)),
                               a_cart=a_pump * draw(st.floats(0.0, 0.95)), kx=draw(st.floats(0, 60)),
                               kd=draw(st.floats(0, 20)), E_target=draw(st.floats(-0.5, 1.0)),
                               w_rest=draw(st.sampled_from([0.0, 1e-3, 0.5])), a_guard=a_guard,
                               x_guard=x_guard,
                               k_guard=max(20.0, math.sqrt(a_guard / x_guard) + 1.0))
    return (EnergyPumpingSwingUp if kind == "pump" else ImplicitEnergyPumpingSwingUp)(gains, ph)


def same(a: float, b: float) -> bool:
    """Equal bit for bit (NaN equal to NaN)."""
    return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1.0, a) == math.copysign(1.0, b))


@SETTINGS
@given(law=laws(), x=state, ref=pos, l_map=length)
def test_every_compiled_law_equals_its_reference(law, x, ref: float, l_map: float) -> None:
    code, row = cp.pack_law(law, l_map)  # type: ignore[misc]
    cmap = coordinate_map_for(law, l_map)
    xs = ExplicitState(*x)
    v_ref, st_ref = law(xs if cmap is None else cmap(xs), ref)
    v, status = K.law(code, row, np.zeros(cp.STATE), *x, ref)
    assert same(v, v_ref), (v, v_ref)
    assert status == int(st_ref)


@SETTINGS
@given(x=state, ref=pos, mode=st.sampled_from([0, 1]),
       th=st.tuples(st.floats(0.01, 0.5), st.floats(0.51, 3.0), st.floats(0.05, 2.0), st.floats(0.01, 0.5),
                    st.floats(0.01, 1.0)))
def test_threshold_selector_equals_reference(x, ref: float, mode: int, th) -> None:
    sel = Selector(SelectorThresholds(theta_enter=th[0], theta_exit=th[1], theta_dot_enter=th[2],
                                      x_enter=th[3], x_dot_enter=th[4]))
    code, row = cp.pack_selector(sel)  # type: ignore[misc]
    assert K.select(code, row, mode, *x, ref) == sel(mode, ExplicitState(*x), ref)


@SETTINGS
@given(x=state, ref=pos, mode=st.sampled_from([0, 1]),
       diag=st.tuples(*(st.floats(0.1, 100.0) for _ in range(4))),
       off=st.tuples(*(st.floats(-0.3, 0.3) for _ in range(6))),
       c_enter=st.floats(0.01, 10.0), gap=st.floats(0.01, 10.0), theta_max=st.floats(0.1, 0.6),
       exit_frac=st.floats(0.0, 1.0))
def test_basin_selector_equals_reference(x, ref, mode, diag, off, c_enter, gap, theta_max, exit_frac) -> None:
    P = np.diag(diag)
    iu = np.triu_indices(4, 1)
    for (i, j), o in zip(zip(*iu, strict=True), off, strict=True):
        P[i, j] = P[j, i] = o * math.sqrt(diag[i] * diag[j])
    sel = BasinSelector(tuple(map(tuple, P.tolist())), c_enter, c_enter + gap, theta_max,
                        theta_exit=exit_frac * theta_max)
    code, row = cp.pack_selector(sel)  # type: ignore[misc]
    assert K.select(code, row, mode, *x, ref) == sel(mode, ExplicitState(*x), ref)


special = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300, -1e300])


@SETTINGS
@given(vb=st.floats(-3.0, 3.0), v=st.one_of(st.floats(-1e4, 1e4), special),
       vmax=st.floats(0.01, 5.0), amax=st.floats(0.01, 500.0), ts=st.sampled_from([1e-4, 1e-3, 2e-3, 0.01]))
def test_integrator_equals_reference(vb: float, v: float, vmax: float, amax: float, ts: float) -> None:
    integ = Integrator(ts, CommandLimits(vmax, amax), vb)
    state = np.zeros(cp.STATE)
    state[1] = integ.v_bar
    lim = np.array([ts, 0.5 * ts, vmax, amax])
    ref = integ.step(v)
    got = K.integrate(state, v, lim)
    assert all(same(a, b) for a, b in zip(got[:2], ref[:2], strict=True)) and got[2] == ref[2]
    assert state[1] == integ.v_bar


@SETTINGS
@given(xh=state, y=state, v=st.floats(-50.0, 50.0), ph=physical(),
       gains=st.tuples(st.floats(0.01, 1.0), st.floats(0.01, 2.0), st.floats(0.01, 1.0),
                       st.floats(0.01, 2.0)),
       ts=st.sampled_from([1e-3, 2e-3, 5e-3]))
def test_estimator_equals_reference(xh, y, v: float, ph: Physical, gains, ts: float) -> None:
    est = StateObserver(ts, ph.l, ph.g, ph.r1, *gains)
    _, row = cp.pack_estimator(est)  # type: ignore[misc]
    state = np.zeros(cp.STATE)
    state[3], state[4:8], state[2] = 1.0, xh, v
    K.estimate(row, state, *y)
    ref = est.step(ExplicitState(*xh), ExplicitState(*y), v)
    assert all(same(a, b) for a, b in zip(state[4:8], ref, strict=True))


@pytest.mark.parametrize("x", [math.pi, -math.pi, 3 * math.pi, 5 * math.pi, -7 * math.pi, 1e17, -0.0, 0.0,
                               2 * math.pi, 1e-300, math.nan])
def test_remainder_and_wrap_match_math_at_ties_and_extremes(x: float) -> None:
    from cartpole_mj.core._math import wrap_angle

    two_pi = 2 * math.pi
    assert same(K.remainder(x, two_pi), math.remainder(x, two_pi))
    assert same(K.wrap_angle(x), wrap_angle(x))


@settings(max_examples=300, deadline=None)
@given(x=st.floats(-1e6, 1e6), y=st.sampled_from([2 * math.pi, 1.0, 0.1, 3.0]))
def test_remainder_matches_math(x: float, y: float) -> None:
    assert same(K.remainder(x, y), math.remainder(x, y))


# --- whole schemes, many periods ---------------------------------------------------------------


@st.composite
def schemes(draw):  # type: ignore[no-untyped-def]
    swingups = ExplicitSwingUp | ImplicitSwingUp | EnergyPumpingSwingUp | ImplicitEnergyPumpingSwingUp
    sw = draw(laws().filter(lambda law: isinstance(law, swingups)))
    stab = draw(laws().filter(lambda law: isinstance(law, PIDPBC | LQR | IDAPBC)))
    if draw(st.booleans()):
        sel = Selector()
    else:
        sel = BasinSelector(((60.0, 2.0, 8.0, 3.0), (2.0, 10.0, 3.0, 4.0), (8.0, 3.0, 5.0, 1.0),
                             (3.0, 4.0, 1.0, 6.0)), draw(st.floats(0.1, 5.0)), 8.0, 0.45,
                            theta_exit=draw(st.floats(0.0, 0.4)))
    ts = draw(st.sampled_from([1e-3, 2e-3]))
    est = None
    if draw(st.booleans()):
        est = StateObserver(ts, 0.3, 9.81, 0.01, 0.3, 0.05, 0.4, 0.1)
    limits = CommandLimits(draw(st.floats(0.3, 3.0)), draw(st.floats(1.0, 50.0)))
    mode = draw(st.sampled_from(["full", "full", "swingup", "stabilizer"]))
    return ControlScheme(sw, stab, sel, ts, limits, draw(length), fixed_mode=mode,
                         estimator=est, estimate_laws=draw(st.booleans()))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scheme=schemes(), seed=st.integers(0, 2**31), v_bar0=st.floats(-0.5, 0.5))
def test_compiled_period_equals_scheme_step_over_many_periods(scheme: ControlScheme, seed: int,
                                                              v_bar0: float) -> None:
    rng = np.random.default_rng(seed)
    cs = cp.compile_scheme(scheme)
    assert cs is not None, cp.why_not_compiled(scheme)
    scheme.reset(v_bar0)
    cs.load(scheme)
    out = np.empty(4)
    # a random walk through the state space that also crosses the selector's gates
    x = rng.uniform([-0.3, -0.1, -0.5, -0.2], [0.3, 0.1, 0.5, 0.2])
    for k in range(400):
        x = x + rng.normal(0.0, [0.02, 0.005, 0.05, 0.02]) if k % 50 else rng.uniform(-4, 4, 4)
        ref = 0.1 * (k // 100)
        xs = ExplicitState(*map(float, x))
        v, cmd, mode, status = scheme.step(xs, ref)
        assert K.period(cs.codes[0], cs.gains[0], cs.limits[0], cs.state[0], *xs, ref, out, True) == 0
        assert same(out[0], v) and same(out[1], cmd) and out[2] == mode and out[3] == int(status), k
    # the state round-trips into the scheme
    v_bar, est = scheme.integrator.v_bar, scheme.estimate
    cs.store(scheme)
    assert scheme.integrator.v_bar == v_bar and scheme.mode == mode
    assert (est is None and scheme.estimate is None) or tuple(scheme.estimate) == tuple(est)


def test_infinite_angle_is_refused_where_the_reference_raises() -> None:
    scheme = ControlScheme(ExplicitSwingUp(), LQR((-40.0, -2.0, -8.0, -3.0)), Selector(), 1e-3,
                           CommandLimits(1.0, 20.0), 0.3)
    cs = cp.compile_scheme(scheme)
    cs.load(scheme)
    before = cs.state.copy()
    with pytest.raises(ValueError):
        scheme.step(ExplicitState(math.inf, 0.0, 0.0, 0.0), 0.0)
    out = np.zeros(4)
    assert K.period(cs.codes[0], cs.gains[0], cs.limits[0], cs.state[0], math.inf, 0.0, 0.0, 0.0, 0.0, out,
                    True)
    assert np.array_equal(cs.state, before)


def test_blocks_without_a_compiled_form_are_named() -> None:
    class Custom(ExplicitSwingUp):
        pass

    scheme = ControlScheme(Custom(), LQR((1.0, 1.0, 1.0, 1.0)), Selector(), 1e-3, CommandLimits(1.0, 20.0),
                           0.3)
    assert cp.compile_scheme(scheme) is None
    assert "Custom" in cp.why_not_compiled(scheme)


def test_stacked_scheme_is_compiled_and_equals_each_run() -> None:
    pid = PIDPBC(PIDPBCGains(KP=-2.0, KI=-1.0, KD=5.0))
    runs = [ControlScheme(ExplicitSwingUp(SwingUpGains(Ebar_star=e)), pid,
                          Selector(), 1e-3, CommandLimits(1.0, 20.0), 0.3) for e in (0.5, 1.44, 2.0)]
    stacked = ControlScheme.stacked(runs, [0.3, 0.3, 0.3])
    reference = ControlScheme.stacked(runs, [0.3, 0.3, 0.3], compiled=False)
    assert stacked._compiled is not None and reference._compiled is None
    rng = np.random.default_rng(3)
    for sc in runs:
        sc.reset()
    for _ in range(200):
        x = rng.uniform(-0.4, 0.4, (4, 3))
        v, cmd, mode, status = stacked.step(ExplicitState(*x), np.zeros(3))
        vr, _, moder, _ = reference.step(ExplicitState(*x), np.zeros(3))
        assert np.allclose(v, vr, rtol=0, atol=1e-12) and np.array_equal(mode, moder)
        for j, sc in enumerate(runs):  # bit for bit the one-run float path
            one = sc.step(ExplicitState(*map(float, x[:, j])), 0.0)
            assert (v[j], cmd[j], mode[j], status[j]) == (one[0], one[1], one[2], int(one[3]))
    assert np.array_equal(stacked.mode, reference.mode)
