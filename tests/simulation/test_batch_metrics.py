"""``batch_run_metrics``: every run's metrics of a batch at once over ``(B, T)`` columns, equal to
:func:`run_metrics` (the one definition, ``MetricsAccumulator``) of each run, value for value, on
synthetic runs built to hit every branch (switches, chattering, end stops, NaN / infinite commands,
starts in the stabiliser, ends in swing-up or outside the hold set, unknown track) and on real batches
with mixed outcomes (success, failure, switching, end-stop contacts)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from cartpole_mj.compose.simulate import simulate_batch, with_energies
from cartpole_mj.core._math import wrap_angle
from cartpole_mj.simulation.metrics import batch_run_metrics, run_metrics
from cartpole_mj.simulation.trajectory import RECORDED, Trajectory
from cartpole_mj.sweep.runner import _wrap
from cartpole_mj.sweep.spec import parse_spec, scenario_config


def _same(a: object, b: object) -> bool:
    """Equal values, NaN equal to NaN, floats bit for bit, types equal (no 1 == 1.0)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    return a == b


def _synthetic(rng: np.random.Generator, b: int, n: int, track: float) -> dict[str, np.ndarray]:
    t = np.broadcast_to(np.arange(n) * 0.01, (b, n)).copy()
    cols = {"t": t}
    cols["theta"] = rng.normal(0.0, 1.5, (b, n)) * rng.choice([0.01, 1.0, 5.0], (b, 1))
    cols["x_c"] = rng.normal(0.0, 0.5, (b, n)) * rng.choice([0.01, 1.0, 3.0], (b, 1))
    cols["theta_dot"] = rng.normal(0.0, 1.0, (b, n))
    cols["x_c_dot"] = rng.normal(0.0, 1.0, (b, n))
    for c in ("v", "v_bar", "force"):
        cols[c] = rng.normal(0.0, 2.0, (b, n))
    kind = rng.integers(0, 6, b)
    mode = np.zeros((b, n))
    for i, k in enumerate(kind):
        if k == 1:  # one clean switch
            mode[i, rng.integers(0, n):] = 1
        elif k == 2:  # chattering
            mode[i] = rng.integers(0, 2, n)
        elif k == 3:  # starts in the stabiliser
            mode[i] = 1
        elif k == 4:  # switches in, then back out
            a = rng.integers(0, n // 2)
            mode[i, a:a + rng.integers(1, n // 2)] = 1
        # k == 0, 5: swing-up only
    cols["mode"] = mode
    cols["status"] = rng.integers(0, 16, (b, n)).astype(float) * (rng.random((b, n)) < 0.2)
    cols["x_c_ref"] = rng.choice([0.0, 0.2], (b, 1)) * np.ones((b, n))
    # runs that end near upright at the reference (stabilised), a NaN force, infinite commands
    settled = rng.random(b) < 0.4
    cols["theta"][settled, -n // 3:] *= 1e-3
    cols["x_c"][settled, -n // 3:] = cols["x_c_ref"][settled, -n // 3:] + 1e-3
    cols["force"][0] = np.nan
    cols["v"][1, ::7] = np.inf
    cols["v_bar"][2, :] = np.nan
    cols["x_c"][3, -1] = track  # at the stop on the last row
    cols["theta"][4, -1] = 2.0  # ends outside the hold set
    cols["theta"][5] = np.nan  # not finite: no metrics (the caller rejects the run)
    return cols


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_metrics_equal_run_metrics_on_synthetic_runs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    b, n, track = 40, 300, 1.2
    cols = _synthetic(rng, b, n, track)
    tracks = np.where(rng.random(b) < 0.5, track, 0.9)
    for track_arg, ts in ((tracks, 0.01), (None, None), (track, None)):
        got = batch_run_metrics(cols, track_arg, ts)
        for i in range(b):
            row = {k: v[i] for k, v in cols.items()}
            if not all(np.isfinite(row[c]).all() for c in ("theta", "x_c", "theta_dot", "x_c_dot")):
                assert got[i] is None
                continue
            row["theta_wrapped"] = wrap_angle(row["theta"])
            tr = None if track_arg is None else float(np.broadcast_to(track_arg, (b,))[i])
            want = run_metrics(Trajectory(row, {}), tr, ts)
            assert _same(got[i], want), (i, {k: (got[i][k], want[k]) for k in want
                                             if not _same(got[i][k], want[k])})


def test_batch_metrics_one_row_and_true_state_runs() -> None:
    rng = np.random.default_rng(3)
    cols = {k: rng.normal(size=(3, 1)) for k in RECORDED}
    cols["mode"] = np.array([[0.0], [1.0], [1.0]])
    got = batch_run_metrics(cols, 1.0, 0.001)
    for i in range(3):
        row = {k: v[i] for k, v in cols.items()}
        row["theta_wrapped"] = wrap_angle(row["theta"])
        assert _same(got[i], run_metrics(Trajectory(row, {}), 1.0, 0.001))
    cols["x_c_true"], cols["theta_true"] = cols["x_c"] * 1.1, cols["theta"] * 0.9
    got = batch_run_metrics(cols, 1.0, 0.001)
    for i in range(3):
        row = {k: v[i] for k, v in cols.items()}
        row["theta_wrapped"] = wrap_angle(row["theta"])
        assert _same(got[i], run_metrics(Trajectory(row, {}), 1.0, 0.001))
    assert got[0]["true_state_recorded"] is True
    with pytest.raises(ValueError, match="no rows"):
        batch_run_metrics({k: np.zeros((2, 0)) for k in RECORDED})


def test_a_batch_of_mixed_outcomes_has_each_runs_own_metrics() -> None:
    """Real batches (the compiled batch inside Batch.step): successes, failures (too short, an
    unreachable energy target), switching, a short track hit; every metric equal to run_metrics of
    the run's own trajectory, bit for bit."""
    spec = parse_spec({
        "sweep": {"seed": 11},
        "base": {"duration": 14.0},
        "grid": {"stabilizer": ["pid-pbc", "lqr"], "track_half_length": [0.35, 1.0], "kv": [120.0, 325.0]},
        "sample": {"n": 2, "m_p": {"uniform": [0.18, 0.22]}},
    }, "t.toml")
    setups = [scenario_config(s.params, s.seed) for s in spec.scenarios()]
    out = simulate_batch([s.config for s in setups], functools.partial(_wrap, setups))
    seen = set()
    for st, res in zip(setups, out, strict=True):
        if isinstance(res, Exception):
            seen.add("error")
            continue
        m = res.metrics
        want = run_metrics(res.trajectory, st.config.plant_params.track_half_length,
                           st.config.control_period)
        assert _same({k: m[k] for k in want}, want)
        # the angle and energies computed over the batch: with_energies's of the run's own columns
        recorded = {c: np.array(res.trajectory[c]) for c in RECORDED}
        own = with_energies(recorded, res.scheme, st.config.design.physical, st.config.swingup.kc)
        for c in ("theta_wrapped", "E", "Ebar", "U", "Hd"):
            assert np.asarray(res.trajectory[c]).tobytes() == np.asarray(own[c]).tobytes(), c
        seen.add("stabilized" if m["stabilized"] else "not stabilized")
        if m["switch_time"] is not None:
            seen.add("switched")
        if m["end_stop_contacts"]:
            seen.add("end stop")
    assert {"stabilized", "not stabilized", "switched", "end stop"} <= seen, seen
