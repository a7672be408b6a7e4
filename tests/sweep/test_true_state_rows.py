"""Every engine records the true state and judges the run on it (issue 23): batch == loop rows."""

from __future__ import annotations

import math

import numpy as np

from cartpole_mj.sweep.runner import METRIC_COLUMNS, run_chunk
from cartpole_mj.sweep.spec import parse_spec

NEW = ("success", "success_measured", "time_to_stabilize", "stabilizer_entries", "max_abs_x_c",
       "max_abs_x_c_measured", "end_stop_contacts", "end_stop_contacts_measured")


def _spec() -> list:
    spec = parse_spec({
        "sweep": {"seed": 4, "batch_size": 16},
        "base": {"duration": 1.5, "mode": "stabilizer", "theta0": 0.05, "theta_dot0": 0.0,
                 "velocity": "difference", "measurement_delay": 0.002},  # one batch: one delay
        "grid": {"noise_theta": [0.0, 0.004]},
        "sample": {"n": 8, "m_p": {"uniform": [0.15, 0.3]}},
    }, "true.toml")
    return spec.scenarios()


def test_batch_and_loop_rows_agree_on_the_true_state_columns() -> None:
    scen = _spec()
    assert len(scen) == 16  # one batch (BATCH_MIN)
    batch = run_chunk(scen, "batch")
    trajs: dict = {}
    loop = run_chunk(scen, "loop", trajectories=trajs)
    assert {r["engine"] for r in batch} == {"batch"} and {r["engine"] for r in loop} == {"loop"}
    assert set(NEW) <= set(METRIC_COLUMNS)
    for b, s in zip(batch, loop, strict=True):
        assert not b["error"] and not s["error"]
        for k in NEW:
            vb, vs = b[k], s[k]
            if isinstance(vb, float) and math.isnan(vb):
                assert math.isnan(vs), k
            else:
                assert np.isclose(vb, vs, rtol=0.0, atol=1e-9), (k, vb, vs)
    # the measurement delay: the recorded true cart position leads the measured one by 2 periods
    for tr in trajs.values():
        x, xt = tr["x_c"], tr["x_c_true"]
        assert not np.array_equal(x, xt) and np.allclose(x[10:], xt[8:-2], atol=1e-12)
    assert all(r["stabilizer_entries"] == 1 for r in loop)  # stabiliser only: it starts in it
