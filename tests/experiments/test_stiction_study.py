"""experiments/stiction_study.py: the stiction angle of the third held-out sample and its CLI errors."""

from __future__ import annotations

import math

import pytest


@pytest.fixture(scope="module")
def study():
    from experiments import stiction_study

    return stiction_study


def test_stiction_angle_of_the_hunting_plant(study):
    """held-out 3 pi:25 (docs/results/envelopes.md, "The third held-out sample"): 8.4 mN m on a
    0.124-kg pendulum holds it within 0.82 deg; its stuck band under the nominal LQR is 0.094 m."""
    from cartpole_mj.compose.registry import make_stabilizer
    from cartpole_mj.sweep.spec import scenario_config

    s = study._scenario("envelope_harsh_heldout3_pi:25")
    c = scenario_config(s.params, s.seed).config
    p = c.plant_params
    ths = study.stiction_angle(p)
    assert ths == pytest.approx(p.hinge_friction / (p.pendulum_mass * p.com_distance * p.g))
    assert math.degrees(ths) == pytest.approx(0.82, abs=0.005)
    k = make_stabilizer("lqr", c.design).K
    assert abs(k[0] / k[1]) * ths == pytest.approx(0.094, abs=0.001)


def test_band_rejects_a_bad_rows_item(study, capsys):
    with pytest.raises(SystemExit) as exc:
        study.main(["band", "--rows", "nosuch=/tmp/x.json"])
    assert exc.value.code == 2
    assert "--rows" in capsys.readouterr().err
