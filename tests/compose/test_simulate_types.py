"""RunConfig refuses wrong types with ParameterError naming the field (issue 21 item 11)."""

from __future__ import annotations

import dataclasses

import numpy as np

from cartpole_mj.compose.simulate import RunConfig
from cartpole_mj.core.params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.core.reference import parse_schedule

WRONG = [  # (field, value, the field named in the error)
    ("scheme", 1, "scheme"), ("scheme", None, "scheme"), ("stabilizer", 2.0, "stabilizer"),
    ("mode", None, "mode"), ("mode", ["full"], "mode"), ("plant", ["mujoco"], "plant"),
    ("plant_params", {"m_c": 1.0}, "plant_params"), ("plant_params", None, "plant_params"),
    ("nominal", "x", "nominal"), ("nominal", {"l": 1.0}, "nominal"), ("nominal", PlantParams(), "nominal"),
    ("swingup", 1.0, "swingup"), ("swingup", None, "swingup"), ("swingup", {"kc": 2.0}, "swingup"),
    ("selector", "a", "selector"), ("selector", None, "selector"),
    ("Q", "1,2,3,4", "Q"), ("Q", None, "Q"), ("Q", 1.0, "Q"), ("Q", (1, 2, 3), "Q"),
    ("Q", (1, 2, 3, "4"), "Q[3]"),
    ("Q", {"a": 1}, "Q"), ("R", "1", "R"), ("R", None, "R"), ("R", [1.0], "R"),
    ("x0", "pi", "x0"), ("x0", None, "x0"), ("x0", 3.14, "x0"), ("x0", (1, 2, 3), "x0"),
    ("x0", (1, 2, 3, "a"), "x_c_dot0"),
    ("duration", "30", "duration"), ("duration", None, "duration"), ("duration", True, "duration"),
    ("duration", [1.0], "duration"), ("control_period", True, "control_period"),
    ("control_period", np.array([0.001]), "control_period"), ("control_period", "0.001", "control_period"),
    ("x_ref", "0:0.5", "x_ref"), ("x_ref", 0.5, "x_ref"), ("x_ref", None, "x_ref"),
    ("x_ref", [(0, 0.5)], "x_ref"),
    ("robust", 1, "robust"), ("robust", "yes", "robust"), ("swingup_law", 3, "swingup"),
    ("swingup_law", None, "swingup"),
    ("design_source", 1, "design"), ("design_source", "identified", "design"),
    ("design_source", ["plant"], "design"),
]


def test_the_table_covers_every_field() -> None:
    assert {f.name for f in dataclasses.fields(RunConfig)} == {w[0] for w in WRONG}


def test_a_wrong_type_is_a_parameter_error_naming_the_field() -> None:
    bad = []
    for field, value, named in WRONG:
        try:
            RunConfig(**{field: value})
            bad.append(f"{field}={value!r}: accepted")
        except ParameterError as exc:
            if exc.field != named or not str(exc).startswith(f"{named}: ") or "\n" in str(exc):
                bad.append(f"{field}={value!r}: {exc}")
        except Exception as exc:  # the defect under test: any other exception
            bad.append(f"{field}={value!r}: {type(exc).__name__}: {exc}")
    assert bad == [], "\n".join(bad)


def test_the_right_types_are_still_accepted() -> None:
    c = RunConfig(nominal=Physical(), swingup=SwingUpGains(), selector=SelectorThresholds(),
                  x_ref=parse_schedule("0:0.5"), Q=np.ones(4), x0=np.zeros(4), duration=np.float64(1.0))
    assert c.x_ref.max_abs() == 0.5 and c.Q == (1.0, 1.0, 1.0, 1.0) and c.duration == 1.0
