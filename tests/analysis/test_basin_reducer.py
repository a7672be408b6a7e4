"""The basin estimate reduces the runs' rows as they come (issue 25: no recorded columns): the same
final states, stay-inside verdicts and peaks as recording the columns and reducing them, bit for bit,
for every stabiliser, with and without a command delay, a motor-limited cart and samples that leave
(diverge, NaN)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.analysis.basin import _draw, _simulate_snf, theta_max_for
from cartpole_mj.compose.registry import DesignSpec, stabilizer_system
from cartpole_mj.core.params import Physical


@pytest.mark.parametrize(("stabilizer", "delay_steps", "motor", "physical"), [
    ("lqr", 20, None, Physical()),
    ("pid-pbc", 0, None, Physical(l=0.3, r1=0.05)),
    ("ida-pbc", 3, (12.0, 0.004), Physical(l=0.7, g=9.7)),
    ("lqr", 0, (8.0, 0.01), Physical(l=1.1, r1=0.0)),
])
def test_reduced_rows_equal_the_recorded_columns(stabilizer: str, delay_steps: int,
                                                 motor: tuple[float, float] | None,
                                                 physical: Physical) -> None:
    law, P = stabilizer_system(stabilizer, DesignSpec(physical, (1.0, 60.0, 1.0, 12.0), 1.0))
    theta_max = theta_max_for(law)
    c_max = 8.0 * theta_max ** 2 / float(np.linalg.inv(P)[0, 0])  # wide: some samples fail
    rng = np.random.Generator(np.random.PCG64(7))
    e, ref = _draw(P, 24, c_max, 0.3, rng)
    x0 = e.copy()
    x0[:, 1] += ref
    x0[:, 3] = np.clip(x0[:, 3], -2.9, 2.9)
    x0[0] = [math.pi - 0.1, 0.0, 30.0, 0.0]  # far out: leaves the angle bound
    args = (law, physical, x0, ref, 0.6, 0.001, (3.0, 30.0), delay_steps, theta_max, 1.0, P, motor)
    got = _simulate_snf(*args)
    want = _simulate_snf(*args, record=True)
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape and g.dtype == w.dtype
        assert np.array_equal(g, w, equal_nan=True)
    assert not got[1].all()  # the far sample left (the verdict is not trivially all-inside)
