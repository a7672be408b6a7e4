"""``RunConfig.to_dict`` (built without ``dataclasses.asdict``'s deep copies) is the asdict form."""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest

from cartpole_mj.compose.simulate import RunConfig
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical, PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.core.reference import parse_schedule


def _reference(config: RunConfig) -> dict:
    out = asdict(config)
    out["x_ref"] = str(config.x_ref)
    out["x0"] = list(config.x0)
    out["nominal"] = asdict(config.design.physical)
    return out


@pytest.mark.parametrize("config", [
    RunConfig(),
    RunConfig(scheme="implicit", stabilizer="ida-pbc", mode="stabilizer",
              x0=ExplicitState(0.2, 0.1, 0.0, 0.0),
              plant_params=PlantParams(m_p=0.27, kv=410.0, r1=0.02, timestep=0.0005, rail_friction=0.3),
              x_ref=parse_schedule("0:0,1.5:0.3,3:-0.2"), Q=(2.0, 50.0, 1.0, 10.0), R=0.5),
    RunConfig(nominal=Physical(l=0.35, g=9.81, r1=0.01), swingup=SwingUpGains(Ebar_star=2.0),
              selector=SelectorThresholds(), robust=True, duration=7.5, control_period=0.002),
    RunConfig(design_source="nominal", swingup_law="energy-pumping",
              plant_params=PlantParams(inner_loop="pi", ki=5.0, measurement_delay=0.003)),
], ids=["default", "implicit-heldout", "nominal-robust", "pi-delay"])
def test_to_dict_is_the_asdict_form(config: RunConfig) -> None:
    got, want = config.to_dict(), _reference(config)
    assert got == want
    assert list(got) == list(want) and json.dumps(got) == json.dumps(want)  # key order too
    for k, v in got.items():  # the nested records are new dicts, not shared with the config
        assert type(v) is type(want[k])
    got["plant_params"]["m_p"] = -1.0
    assert config.plant_params.m_p != -1.0 and config.to_dict() == want
