"""Thesis section 6.5: explicit vs implicit, analytically (6.30)-(6.32) and in closed loop (SNF, MuJoCo)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.cli import main
from cartpole_mj.compose.registry import DesignSpec, make_stabilizer
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.controllers.ida_pbc import IDAPBC, IDAPBCGains, md_matrix
from cartpole_mj.controllers.implicit_swingup import ImplicitSwingUp
from cartpole_mj.controllers.pid_pbc import PIDPBC
from cartpole_mj.controllers.swingup import ExplicitSwingUp
from cartpole_mj.core.coords import ExplicitState, ImplicitState, to_implicit
from cartpole_mj.core.params import Physical, PlantParams, SwingUpGains
from cartpole_mj.core.reference import parse_schedule
from cartpole_mj.design import lqr_design
from cartpole_mj.design.ida_pbc import pid_pbc_from_ida

REPO = Path(__file__).resolve().parents[2]
GAIN_SETS = [IDAPBCGains(0.0978, 0.2102, -0.0309, 1.0, 1.1302),   # Table 6.2
             IDAPBCGains(0.0967, 0.2105, -0.0311, 1.0, 1.1243),   # r1 = 0 set
             IDAPBCGains(0.4, 1.3, -0.25, 3.0, 0.7)]              # arbitrary, (6.22) holds


def _random_explicit(n: int, seed: int) -> ExplicitState:
    rng = np.random.default_rng(seed)
    return ExplicitState(rng.uniform(-math.pi, math.pi, n), rng.uniform(-1.0, 1.0, n),
                         rng.uniform(-6.0, 6.0, n), rng.uniform(-2.0, 2.0, n))


# --- 6.5.1 analytical comparison ------------------------------------------------------------------

@pytest.mark.parametrize("gains", GAIN_SETS)
@pytest.mark.parametrize("ka", [1.0, 0.4, -1.7])
def test_reduced_target_inertia_and_potential_equal_pid_pbc(gains: IDAPBCGains, ka: float) -> None:
    """dh^T Md^-1 dh = Md(q) (6.30) and Vd(h(q)) = Vd(q) (6.31) under the 6.5.1 gain mapping."""
    ph = Physical(l=0.484)
    l = ph.l
    ida = IDAPBC(gains, ph)
    pid = PIDPBC(pid_pbc_from_ida(gains, ph, ka=ka), ph)
    md_inv = np.linalg.inv(np.array(md_matrix(gains)))
    xs = _random_explicit(300, 21)
    for i in range(300):
        x = ExplicitState(*(float(c[i]) for c in xs))
        th = x.theta
        dh = np.array([[l * math.cos(th), 0.0], [-l * math.sin(th), 0.0], [0.0, 1.0]])
        reduced = dh.T @ md_inv @ dh
        m11, m12, m22 = pid.inertia(th)
        np.testing.assert_allclose(reduced, [[m11, m12], [m12, m22]], rtol=1e-10)
        r = to_implicit(x, l)
        assert ida.potential(r, 0.3) == pytest.approx(pid.potential(th, x.x_c, 0.3), rel=1e-10, abs=1e-12)
        assert ida.storage(r, 0.3) == pytest.approx(pid.storage(x, 0.3), rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("e_star", [0.0, 1.44, 2.54])
def test_explicit_and_implicit_swingup_are_the_same_function(e_star: float) -> None:
    ph = Physical()
    gains = SwingUpGains(Ebar_star=e_star, K_Delta=0.5)
    ex, im = ExplicitSwingUp(gains, ph), ImplicitSwingUp(gains, ph)
    xs = _random_explicit(1000, 22)
    ref = np.linspace(-0.5, 0.5, 1000)
    rs = to_implicit(xs, ph.l)
    v_e, hit_e = ex(xs, ref)
    v_i, hit_i = im(rs, ref)
    np.testing.assert_allclose(v_i, v_e, rtol=1e-11, atol=1e-11)
    np.testing.assert_array_equal(hit_i, hit_e)
    np.testing.assert_allclose(im.storage(rs, ref), ex.storage(xs, ref), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(im.energy(rs), ex.energy(xs), rtol=1e-12, atol=1e-12)
    for i in range(0, 1000, 50):  # the scalar paths too
        x = ExplicitState(*(float(c[i]) for c in xs))
        r = ImplicitState(*(float(c[i]) for c in rs))
        assert im(r, float(ref[i]))[0] == pytest.approx(ex(x, float(ref[i]))[0], rel=1e-11, abs=1e-11)


def test_stabilisers_agree_at_rest_and_differ_only_in_velocity_terms() -> None:
    """Same Md, Vd (6.30)-(6.31) => the same command at rest; the damping terms differ off the upright."""
    ph = Physical()
    spec = DesignSpec(ph)
    pid, ida = make_stabilizer("pid-pbc", spec), make_stabilizer("ida-pbc", spec)
    rng = np.random.default_rng(23)
    for _ in range(300):
        x = ExplicitState(float(rng.uniform(-0.45, 0.45)), float(rng.uniform(-1, 1)), 0.0, 0.0)
        assert ida(to_implicit(x, ph.l), 0.2)[0] == pytest.approx(pid(x, 0.2)[0], rel=1e-10, abs=1e-10)
    moving = ExplicitState(0.2, 0.0, 1.0, 0.0)
    v_pid, v_ida = pid(moving, 0.0)[0], ida(to_implicit(moving, ph.l), 0.0)[0]
    assert abs(v_ida - v_pid) > 0.05 * abs(v_pid)


# --- IDA-PBC in closed loop: Fig. 6.5 and Fig. 6.6 on the SNF and MuJoCo ---------------------------

THESIS_IMPLICIT_X0 = ExplicitState(math.atan2(0.1655, 0.4548), 0.0, 0.0, 0.0)  # x_p, y_p of Fig. 6.5


def test_thesis_implicit_initial_state_is_on_the_constraint() -> None:
    assert math.hypot(0.1655, 0.4548) == pytest.approx(0.484, abs=1e-4)
    assert math.degrees(THESIS_IMPLICIT_X0.theta) == pytest.approx(20.0, abs=0.01)  # theta(0) = pi/9


@pytest.mark.parametrize("plant", ["snf", "mujoco"])
def test_ida_pbc_stabilises_from_the_thesis_implicit_state(plant: str) -> None:
    """Fig. 6.5: r1 = 0, x_c* = 0, from x_p = 0.1655, y_p = 0.4548, rho = 0."""
    cfg = RunConfig(scheme="implicit", mode="stabilizer", plant=plant, plant_params=PlantParams(r1=0.0),
                    x0=THESIS_IMPLICIT_X0, duration=10.0)
    res = simulate(cfg)
    tr = res.trajectory
    assert res.metrics["stabilized"]
    assert abs(tr["theta_wrapped"][-1]) < 1e-6 and abs(tr["x_c"][-1]) < 1e-6
    assert np.max(np.abs(tr["theta_wrapped"])) < math.radians(20.01)  # never tilts further
    hd = tr["Hd"][:-1]
    assert hd[-1] < 1e-6 * hd[0]  # the target Hamiltonian has been dissipated
    assert res.metrics["events"]["denominator_guard"] == 0


@pytest.mark.parametrize("plant", ["snf", "mujoco"])
def test_ida_pbc_tracks_the_fig_6_6_steps(plant: str) -> None:
    """Fig. 6.6-6.7: r1 = 0.0276, from the upright, x_c* = 0.5 / -0.5 / 0 m on [0,5) / [5,10) / [10,15]."""
    cfg = RunConfig(scheme="implicit", mode="stabilizer", plant=plant, x0=ExplicitState(0.0, 0.0, 0.0, 0.0),
                    duration=15.0, x_ref=parse_schedule("0:0.5,5:-0.5,10:0"))
    res = simulate(cfg)
    tr = res.trajectory
    t = tr["t"]
    for t_end, target in ((4.999, 0.5), (9.999, -0.5), (15.0, 0.0)):
        k = int(np.searchsorted(t, t_end))
        assert abs(tr["x_c"][min(k, len(t) - 1)] - target) < 1e-3, t_end
    assert np.max(np.abs(tr["theta_wrapped"])) < math.radians(12.0)
    vb = tr["v_bar"][:-1]
    assert np.all(np.isfinite(vb)) and np.max(np.abs(vb)) < 1.2
    # the largest acceleration is the linear response K_LQR[1] * 1 m to the 1-m step at t = 5 s
    k2 = abs(lqr_design(Physical()).K.ravel()[1])
    assert np.max(np.abs(tr["v"][:-1])) == pytest.approx(k2, rel=0.01)
    assert res.metrics["events"] == {"denominator_guard": 0, "nonfinite_command": 0,
                                     "acceleration_limit": 0, "velocity_limit": 0}


# --- the MuJoCo comparison of 6.5.2 (short version of experiments/compare_schemes.py) --------------

def _compare_module():
    from experiments import compare_schemes

    return compare_schemes


def test_full_schemes_side_by_side_on_mujoco() -> None:
    mod = _compare_module()
    rows = mod.compare(["default+steps"])
    ex, im = rows
    assert (ex["scheme"], im["scheme"]) == ("explicit", "implicit")
    # the swing-up laws are the same function: identical trajectories and switch time
    assert ex["switch_time"] is not None and ex["switch_time"] == im["switch_time"]
    assert ex["diff_before_switch"] < 1e-9
    # the stabilisers share K_LIN and Hd but not their higher-order terms: small, non-zero differences
    assert 1e-5 < ex["diff_after_switch"] < 0.05
    for r in rows:
        assert r["drops"] == 0 and r["stabilized"]
        assert all(e is not None and e < 1e-3 for e in r["segment_errors"][1:])
        assert all(np.isfinite(p) for p in (*r["peak_v_bar"], *r["peak_force"]))
    table = mod.markdown_table(rows)
    assert table.count("\n") == 3 and "| default+steps | implicit |" in table


def test_cli_runs_the_implicit_scheme_end_to_end(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "--scheme", "implicit", "--duration", "14", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["switch_time"] is not None and m["stabilized"]
    assert main(["run", "--stabilizer", "ida-pbc", "--mode", "stabilizer", "--theta0", "0.2",
                 "--duration", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stabilized"]
    assert main(["run", "--stabilizer", "ida-pbd", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "stabilizer" in err and err.count("\n") == 1
