"""x_c* schedules."""

from __future__ import annotations

import pytest

from cartpole_mj.core.params import ParameterError
from cartpole_mj.core.reference import Schedule, parse_schedule


def test_fig_4_10_schedule() -> None:
    s = parse_schedule("0:0.5,5:-0.5,10:0")
    assert [s(t) for t in (0.0, 4.999, 5.0, 9.9, 10.0, 99.0)] == [0.5, 0.5, -0.5, -0.5, 0.0, 0.0]
    assert str(s) == "0:0.5,5:-0.5,10:0"
    assert s.max_abs() == 0.5


def test_constant() -> None:
    assert parse_schedule("0.25")(3.0) == 0.25
    assert Schedule()(1.0) == 0.0


@pytest.mark.parametrize("text", ["", "a", "0:1,foo", "1:0", "0:0,2:1,1:0", "0:nan", "0:1:2", "0:0,inf:1"])
def test_malformed_schedules_are_rejected(text: str) -> None:
    with pytest.raises(ParameterError) as err:
        parse_schedule(text)
    assert err.value.field == "x_ref"
