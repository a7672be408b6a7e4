"""Strict JSON (:mod:`cartpole_mj.core.jsonsafe`): never a NaN or Infinity literal."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cartpole_mj.core.jsonsafe import NULL_REASONS, dumps


def _strict(text: str) -> object:
    def refuse(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_values_at_any_depth_become_null_with_their_reason() -> None:
    obj = {"a": math.nan, "b": [1.0, math.inf, {"c": np.float64(-np.inf)}], "d": np.array([1.0, np.nan]),
           "e": np.int64(3), "f": "text"}
    out = _strict(dumps(obj))
    assert out["a"] is None and out["b"][1] is None and out["b"][2]["c"] is None and out["d"] == [1.0, None]
    assert out["e"] == 3 and out["f"] == "text"
    assert set(out[NULL_REASONS]) == {"a", "b[1]", "b[2].c", "d[1]"}


def test_finite_output_has_no_reasons_and_a_bare_value_is_wrapped() -> None:
    assert _strict(dumps({"x": 1.5})) == {"x": 1.5}
    assert _strict(dumps(math.nan)) == {"value": None, NULL_REASONS: {".": "not finite: nan"}}


def test_an_unknown_type_still_fails_loudly() -> None:
    with pytest.raises(TypeError):
        dumps({"x": object()})
