"""``identify`` with its defaults on a drive that reaches its force limit, and the pieces that make
the fit cheap (issue 22 items 1-2).

A PI drive at its limit breaks the loop's equation: the fit leaves the saturated rows out (the
linear start flags them, :attr:`cartpole_mj.sysid.linear.LinearFit.saturated_rows`; windows move off
them and stop before them) and fits the limit alone on them afterwards, saying so in the output.
"""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.blas_threads import blas_thread_counts, single_blas_thread
from cartpole_mj.sysid.combinations import relative_errors
from cartpole_mj.sysid.identify import SATURATION_MIN, _allowed, _windows, identify
from cartpole_mj.sysid.linear import _lsq_offsets, linear_fit
from tests.sysid.test_identify_pi import HIDDEN_PI_PLANTS, pi_recording


def test_single_blas_thread_sets_one_thread_and_restores() -> None:
    """Inside the block every loaded BLAS (numpy's and scipy's OpenBLAS) runs on one thread; after
    it, the previous counts are back (an SVD of the fit's size gives the same numbers). The suite's
    processes start with one BLAS thread (tests/conftest.py), so the test first gives them two."""
    from threadpoolctl import threadpool_limits

    if not blas_thread_counts():
        pytest.skip("no BLAS that threadpoolctl knows is loaded")
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_thread_counts()
        assert before == [2] * len(before)
        J = np.random.default_rng(0).standard_normal((2000, 30))
        s0 = np.linalg.svd(J, compute_uv=False)
        with single_blas_thread():
            assert blas_thread_counts() == [1] * len(before)
            s1 = np.linalg.svd(J, compute_uv=False)
        assert blas_thread_counts() == before
        np.testing.assert_allclose(s1, s0, rtol=1e-12)
        with single_blas_thread(False):
            assert blas_thread_counts() == before


def test_group_offsets_equal_indicator_columns() -> None:
    """The PI start's per-segment offsets by demeaning give the regression with one indicator column
    per group (the rows x groups matrix the start used to build), an unused group offset 0."""
    rng = np.random.default_rng(1)
    n, g = 3000, 12
    A = rng.standard_normal((n, 4))
    group = np.sort(rng.integers(0, g, n))
    use = rng.random(n) > 0.1
    use[group == 5] = False  # a group with no used row
    b = A @ [1.0, -2.0, 0.5, 3.0] + rng.standard_normal(g)[group] + 0.01 * rng.standard_normal(n)
    coef, off = _lsq_offsets(A, b, group, use)
    O = np.zeros((n, g))
    O[np.arange(n), group] = 1.0
    full = np.linalg.lstsq(np.column_stack([A, O])[use], b[use], rcond=None)[0]
    np.testing.assert_allclose(coef, full[:4], rtol=1e-9, atol=1e-12)
    has = np.bincount(group[use], minlength=g) > 0
    np.testing.assert_allclose(off[has], full[4:][has], rtol=1e-9, atol=1e-12)
    assert off[5] == 0.0


def test_windows_move_off_forbidden_rows_and_stop_before_them() -> None:
    """A window starting on a forbidden row starts at the next allowed one; it compares rows up to
    the next forbidden row or its own end; one with too few rows left is dropped; no forbidden row
    is compared and no row is compared twice."""
    rows, n = 1001, 100
    forbidden = np.zeros(rows, dtype=bool)
    forbidden[150:180] = True  # inside window 1 (compares 101..200)
    forbidden[295:310] = True  # over the start of window 3 (start 300)
    forbidden[395:490] = True  # window 4 (start 400): 10 rows left, dropped
    starts = np.arange(10) * n
    s, mask = _allowed(starts, n, forbidden, rows)
    assert 400 not in s and 490 not in s
    assert s[1] == 100 and mask[1].sum() == 49  # rows 101..149
    assert 310 in s
    compared = np.concatenate([st + 1 + np.flatnonzero(m) for st, m in zip(s, mask, strict=True)])
    assert not forbidden[compared].any()
    assert len(np.unique(compared)) == len(compared)
    assert compared.max() <= rows - 1


@pytest.fixture(scope="module")
def saturating_8s() -> dict:
    return pi_recording(HIDDEN_PI_PLANTS["stiff_saturating"], 8.0, 0.001)


def test_linear_start_flags_the_saturated_rows(saturating_8s) -> None:
    """The linear start's saturated rows (per recording, per row): the share it reports, in runs."""
    lin = linear_fit([saturating_8s], PlantParams(), 0.001, tuple(range(4)), pi=True)
    assert lin.saturation >= SATURATION_MIN
    (flags,) = lin.saturated_rows
    assert len(flags) == len(saturating_8s["t"])
    assert flags.mean() >= lin.saturation * 0.95  # the saturated rows and those near the limit
    edges = np.flatnonzero(np.diff(flags.astype(int)))
    assert len(edges) >= 2 and np.min(np.diff(edges)[::2]) >= 3  # runs, not scattered rows


def test_windows_with_forbidden_rows_mask_them(saturating_8s) -> None:
    """``_windows`` with forbidden rows: no compared row of any window is forbidden."""
    lin = linear_fit([saturating_8s], PlantParams(), 0.001, (0,), pi=True)
    (flags,) = lin.saturated_rows
    win = _windows([saturating_8s], 0.5, 5, PlantParams(), [flags])
    assert win.mask is not None and win.mask.shape == win.theta.shape
    for (_, start), m in zip(win.rows, win.mask, strict=True):
        assert not flags[start + 1 + np.flatnonzero(m)].any()


@pytest.fixture(scope="module")
def saturating_8s_exact() -> dict:
    """The same excitation, the emulator's exact positions."""
    from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
    from cartpole_mj.sysid.excite import excite

    h = HIDDEN_PI_PLANTS["stiff_saturating"]
    r = excite(PlantParams(), 8.0, 0.001, seed=1, plant=MuJoCoPlant(h, 0.001), plateaus=True)
    return {k: np.asarray(r.trajectory.columns[k]) for k in ("t", "theta", "x_c", "v_bar")}


def test_defaults_leave_the_saturated_rows_out_and_fit_the_limit_alone(saturating_8s_exact) -> None:
    """CI version (8 s at 1 kHz, exact positions, the drive at its 10-N limit in 8.8 % of the rows,
    delay scanned to 3 ms, the main fit on evenly spread windows of 4000 physics steps per
    evaluation: 6 s of CPU measured, 16 s with all of them): the saturated rows (and
    those near the limit) are left out of the main fit and the output says how many (``note`` and
    numbers); the force limit is fitted alone on the windows that hold them (measured 0.3 % per mass)
    and its residual joins the verdict; good, the delay exact, every identifiable combination within
    5 % (measured: <= 2.4 %, r2 per mass). Without :data:`SATURATED_WINDOWS` none of the
    ``left_out`` output exists."""
    h = HIDDEN_PI_PLANTS["stiff_saturating"]
    res = identify([saturating_8s_exact], None, window=0.5, max_delay=0.003, max_nfev=30, nthread=1,
                   max_fit_steps=4000)
    note = res.structure["force_limit"]
    assert note["identified"] is True and "left out" in note["note"] and "alone" in note["note"]
    assert note["left_out"]["rows"] > 0 and note["fitted_alone"]["windows"] >= 1
    got = res.params
    assert got.force_limit / (got.m_c + got.pendulum_mass) == pytest.approx(
        h.force_limit / (h.m_c + h.pendulum_mass), rel=0.05)
    assert "force_limit" in res.estimates and np.isfinite(res.saturated_ratio)
    d = res.as_dict()
    assert d["structure"]["force_limit"]["left_out"]["share"] > 0 and "saturated_noise_ratio" in d
    assert res.verdict == "good" and got.inner_loop == "pi"
    assert got.actuation_delay == pytest.approx(h.actuation_delay)
    err = relative_errors(got, h)
    assert all(v < 0.05 for v in err.values()), err


def test_fast_pi_integral_equals_the_row_by_row_recurrence(saturating_8s) -> None:
    """The fit's PI integral (one cumulative sum where the clamp never binds, else the recurrence on
    Python floats) equals :func:`cartpole_mj.sysid.replay.pi_integral`: bit for bit where the clamp
    binds, to rounding where it does not; with and without a delay."""
    from cartpole_mj.sysid.identify import _pi_integral
    from cartpole_mj.sysid.replay import pi_integral

    for limit, ki in ((10.0, 3000.0), (60.0, 30.0)):
        p = PlantParams(inner_loop="pi", ki=ki, force_limit=limit)
        for d in (0, 3):
            slow, fast = pi_integral(saturating_8s, p, 0.001, d), _pi_integral(saturating_8s, p, 0.001, d)
            if np.max(np.abs(slow)) >= 0.999 * limit / ki:  # the clamp binds: the same arithmetic
                np.testing.assert_array_equal(fast, slow)
            else:
                np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("exact", [True, False])
def test_cli_no_options_on_a_saturating_drive_20_s_at_1_khz(tmp_path, capsys, exact) -> None:
    """Slow, issue 22 item 2 on the saturating drive: the ``pi_loop`` drive of
    experiments/calibrate_hidden.py (ki 3000, 12-N limit, reached in 2-6 % of the rows of the default
    excitation), 20 s at 1 kHz as ``calibrate`` excites it without a base plant, exact or noisy
    positions; ``identify REC --out F --json`` with no other option: verdict good (the main fit and
    the force limit's own fit), PI, the delay exact, every identifiable combination within 5 % and
    the force limit per mass within 5 %; the output says the saturated rows were left out."""
    import json

    from cartpole_mj.cli import main
    from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
    from cartpole_mj.schema import load_plant_file
    from cartpole_mj.sysid.excite import excite
    from experiments.calibrate_hidden import HIDDEN
    from tests.sysid_cases import positions_only
    from tests.sysid_hidden import save

    h = HIDDEN["pi_loop"]
    r = excite(PlantParams(), 20.0, 0.001, nudge=1.0, seed=0, plant=MuJoCoPlant(h, 0.001), plateaus=True)
    cols = r.trajectory.columns if exact else positions_only(r.trajectory.columns, 3)
    rec = save({k: np.asarray(cols[k]) for k in ("t", "theta", "x_c", "v_bar")}, tmp_path / "rec.npz")
    out = tmp_path / "plant.toml"
    assert main(["identify", str(rec), "--out", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["verdict"] == "good" and d["saturated_noise_ratio"] <= 3.0, d["noise_ratio"]
    note = d["structure"]["force_limit"]
    assert note["left_out"]["rows"] > 0 and "left out" in note["note"]
    got = load_plant_file(out)
    assert got.inner_loop == "pi" and got.actuation_delay == h.actuation_delay
    err = relative_errors(got, h)
    assert all(v < 0.05 for v in err.values()), err
    assert got.force_limit / (got.m_c + got.pendulum_mass) == pytest.approx(
        h.force_limit / (h.m_c + h.pendulum_mass), rel=0.05)
