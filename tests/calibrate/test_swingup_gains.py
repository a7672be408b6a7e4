"""The swing-up gains of the calibrated design (:func:`cartpole_mj.calibrate.workflow.swingup_gains_for`)."""

from __future__ import annotations

import pytest

from cartpole_mj.calibrate.workflow import swingup_gains_for
from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.swingup import check_swingup


@pytest.mark.parametrize("l", [0.2, 0.3, 0.484])
def test_a_pendulum_up_to_the_thesis_keeps_the_thesis_gains(l):
    assert swingup_gains_for(PlantParams(l=l)) == SwingUpGains()


@pytest.mark.parametrize(("l", "kv"), [(0.7, 25.551), (0.9, 30.701)])
def test_a_long_pendulum_gets_the_kv_that_4_11_needs(l, kv):
    p = PlantParams(l=l)
    with pytest.raises(DesignError, match=r"\(4.11\)"):  # the thesis gains fail (4.11) here
        check_swingup(SwingUpGains(), p.nominal())
    g = swingup_gains_for(p)
    assert abs(g.KV - kv) < 1e-3
    check_swingup(g, p.nominal())  # holds, at the thesis target and at the preset's
    check_swingup(SwingUpGains(KV=g.KV, Ebar_star=2.0), p.nominal())
