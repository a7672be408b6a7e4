"""The batch's per-run model fields come from MuJoCo's compiler without a Python MjModel per run
(``plant.mujoco_batch.parameter_values``): bit for bit ``build_model``'s, on held-out plants of every
structure, and the batch they build is ``make_batch``'s of the compiled models, field for field."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from mujoco.batch import MODEL_FIELDS

from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.model import structure
from cartpole_mj.plant.mujoco_batch import (
    _field,
    _parameter_fields,
    batch_from_params,
    build_model,
    indexed_model,
    make_batch,
    parameter_field,
    parameter_values,
)

HELD_OUT = [
    PlantParams(m_p=0.137, kv=211.0, r1=0.013, r2=0.7),
    PlantParams(m_p=0.31, l=0.37, m_c=1.7, kv=480.0, track_half_length=0.61),
    PlantParams(m_rod=0.05, rail_friction=0.3, hinge_friction=0.02),
    PlantParams(timestep=0.0005, g=9.79, velocity_limit=2.2, force_limit=41.0),
    PlantParams(inner_loop="pi", ki=3.0, kv=260.0),
    PlantParams(actuation_delay=0.003, measurement_delay=0.002, m_p=0.22),
]


@pytest.mark.parametrize("p", HELD_OUT, ids=range(len(HELD_OUT)))
def test_parameter_fields_are_the_compiled_models_bit_for_bit(p: PlantParams) -> None:
    parameter_values(replace(p, m_p=p.m_p * 1.5))  # the structure's scratch exists: the raw path
    parameter_values.cache_clear()
    m = build_model(p)
    for name in _parameter_fields(structure(p)):
        assert np.asarray(_field(m, name)).tobytes() == parameter_field(p, name).tobytes(), name


def test_every_model_field_of_the_raw_compile_is_build_models() -> None:
    """Not only the parameter fields: the whole compiled model (into the scratch) is spec.compile()'s."""
    from cartpole_mj.plant.mujoco_batch import _RAW

    for p in HELD_OUT[:4]:
        parameter_values.cache_clear()
        parameter_values(p)
        scratch, _ = _RAW._scratch[structure(p)]
        m = build_model(p)
        if scratch.nbuffer != m.nbuffer:
            continue
        parameter_values.cache_clear()
        parameter_values(p)  # compiled into the scratch
        for name in sorted(MODEL_FIELDS):
            try:
                a, b = np.asarray(_field(scratch, name)), np.asarray(_field(m, name))
            except AttributeError:
                continue
            assert a.tobytes() == b.tobytes(), name


def test_batch_from_params_is_make_batch_field_for_field() -> None:
    rng = np.random.default_rng(7)
    ps = [PlantParams(m_p=float(rng.uniform(0.1, 0.4)), kv=float(rng.uniform(150, 600)),
                      r1=float(rng.uniform(0, 0.02))) for _ in range(9)] + [PlantParams()] * 2
    base = indexed_model(ps[0])
    new = batch_from_params(ps, 1, base)
    old = make_batch([build_model(p) for p in ps], 1, base=base)
    for name in _parameter_fields():
        a, b = new.expanded(name), old.expanded(name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.tobytes() == b.tobytes(), name
    same = batch_from_params([PlantParams()] * 3, 1)  # nothing differs: nothing expanded
    assert all(same.expanded(n) is None for n in _parameter_fields())
