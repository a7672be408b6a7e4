"""The schema's records: dataclass behaviour kept, every range and cross-field rule enforced once."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle

import pytest

from cartpole_mj.compose.simulate import RunConfig
from cartpole_mj.core.params import (
    ParameterError,
    Physical,
    PIDPBCGains,
    PlantParams,
    SelectorThresholds,
    SwingUpGains,
)
from cartpole_mj.core.reference import Schedule
from cartpole_mj.plant.sensing import Impulse, SensorSpec
from cartpole_mj.schema import RUN_MODES, delay_periods, field_unit
from cartpole_mj.schema.documents import PlantTable, parameter_types

RECORDS = (PlantParams, Physical, SwingUpGains, SelectorThresholds, SensorSpec)


@pytest.mark.parametrize("cls", RECORDS)
def test_records_stay_frozen_hashable_dataclasses(cls) -> None:
    a, b = cls(), cls()
    assert dataclasses.is_dataclass(a) and a == b and hash(a) == hash(b)
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(a, name, 1.0)
    assert pickle.loads(pickle.dumps(a)) == a
    c = copy.copy(a)  # what sweep/batch.py:stack does
    object.__setattr__(c, name, 123.0)
    assert getattr(c, name) == 123.0 and getattr(a, name) != 123.0


def test_replace_validates_again_and_ints_become_floats() -> None:
    p = dataclasses.replace(PlantParams(), kv=100)
    assert p.kv == 100.0 and type(p.kv) is float
    with pytest.raises(ParameterError) as err:
        dataclasses.replace(p, kv=0)
    assert err.value.field == "kv" and str(err.value) == "kv: must be in [0.001, 1e+07], got 0.0"


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(PlantParams)])
def test_every_plant_range_is_enforced_with_the_field_named(name: str) -> None:
    default = getattr(PlantParams(), name)
    for bad in (-1e9, 1e9, math.nan, math.inf, True, "1.0"):
        with pytest.raises(ParameterError) as err:
            PlantParams(**{name: bad})
        assert err.value.field == name and str(err.value).startswith(f"{name}: must be"), str(err.value)
    assert getattr(PlantParams(**{name: default}), name) == default


@pytest.mark.parametrize(("make", "field", "words"), [
    (lambda: SwingUpGains(kc=1.0), "kc", "must be > 1"),
    (lambda: SwingUpGains(Ebar_star=-0.1), "Ebar_star", "non-negative"),
    (lambda: SwingUpGains(KV=0.0), "KV", "must be > 0"),
    (lambda: SwingUpGains(ky=-1.0), "ky", "must be >= 0"),
    (lambda: SelectorThresholds(theta_exit=0.05), "theta_exit", "hysteresis"),
    (lambda: SelectorThresholds(theta_exit=4.0), "theta_exit", "(0, 3.14159]"),
    (lambda: Physical(l=0.0), "l", "must be in [0.01, 100]"),
    (lambda: PIDPBCGains(1.0, 2.0, math.nan), "KD", "finite"),
    (lambda: PIDPBCGains(1.0, 2.0), "KD", "missing"),
    (lambda: SensorSpec(velocity_filter_hz=0.0), "velocity_filter_hz", "must be > 0"),
    (lambda: SensorSpec(velocity="magic"), "velocity", "must be one of auto, true, difference"),
    (lambda: Impulse(-1.0, 0.1), "impulse_time", "must be >= 0"),
    (lambda: Impulse(1.0, math.inf), "impulse_dtheta_dot", "finite"),
    (lambda: PlantParams(mass=1.0), "mass", "unknown parameter"),
])
def test_rules_name_their_field(make, field: str, words: str) -> None:
    with pytest.raises(ParameterError) as err:
        make()
    assert err.value.field == field and words in err.value.message, str(err.value)


@pytest.mark.parametrize(("changes", "field", "words"), [
    ({"duration": 0.0005}, "duration", "at least one control period"),
    ({"duration": 0.0}, "duration", "must be in (0, 3600]"),
    ({"control_period": 0.0015}, "control_period", "whole multiple of the physics timestep"),
    ({"x0": (math.pi, 1.0, 0.0, 0.0)}, "x_c0", "inside the track"),
    ({"x0": (math.pi, 0.0, 0.0, 3.0)}, "x_c_dot0", "velocity limit"),
    ({"x0": (200.0, 0.0, 0.0, 0.0)}, "theta0", "must be in (-100, 100)"),
    ({"x0": (1.0, 0.0)}, "x0", "4 numbers"),
    ({"x_ref": Schedule.constant(1.0)}, "x_ref", "inside the track"),
    ({"Q": (1.0, 2.0)}, "Q", "must be 4 numbers"),
    ({"R": 0.0}, "R", "must be in [1e-06, 1e+06]"),
    ({"mode": "hover"}, "mode", "must be one of full, swingup, stabilizer"),
    ({"plant": "rig"}, "plant", "must be one of mujoco, snf"),
    ({"scheme": "quantum"}, "scheme", "unknown scheme"),
    ({"stabilizer": "pid"}, "stabilizer", "unknown stabilizer"),
])
def test_run_rules(changes: dict, field: str, words: str) -> None:
    with pytest.raises(ParameterError) as err:
        RunConfig(**changes)
    assert err.value.field == field and words in err.value.message, str(err.value)


def test_run_rules_that_hold() -> None:
    assert RunConfig(duration=0.001).duration == 0.001  # exactly one period
    assert RunConfig(plant="snf", control_period=0.0015).control_period == 0.0015  # no timestep on the SNF
    assert RunConfig(control_period=0.004, plant_params=PlantParams(timestep=0.002)).control_period == 0.004
    assert RunConfig(Q=[1, 2, 3, 4]).Q == (1.0, 2.0, 3.0, 4.0)
    assert RunConfig(x0=(3, 0, 0.5, 0)).x0.theta == 3.0


def test_delay_is_given_and_reported_in_ms() -> None:
    assert delay_periods(20, 0.001) == 20 and delay_periods(0.0, 0.001) == 0
    with pytest.raises(ParameterError, match=r"^delay_ms: must be in \[0, 10000\] ms, got -5 ms$"):
        delay_periods(-5, 0.001)
    with pytest.raises(ParameterError, match=r"^delay_ms: 1.5 ms is not a whole multiple of the control "
                                             r"period 1 ms$"):
        delay_periods(1.5, 0.001)
    with pytest.raises(ParameterError, match="delay_ms"):
        delay_periods(True, 0.001)


def test_run_modes_are_the_schemes_modes() -> None:
    from cartpole_mj.blocks.scheme import FIXED_MODES

    assert RUN_MODES == FIXED_MODES


def test_a_plant_field_is_declared_once_and_reaches_every_input() -> None:
    """The plant-file table, the sweep keys and the experiment [plant] table come from the fields."""
    names = [f.name for f in dataclasses.fields(PlantParams)]
    assert list(PlantTable.model_fields) == names
    assert set(names) <= set(parameter_types())
    assert all(field_unit(PlantParams, n)[0] for n in names)  # every field says its unit
