"""Piecewise-constant reference schedules for ``x_c*`` (Fig. 4.10, 6.6, 6.12).

Text form (CLI, configs): ``"T0:X0,T1:X1,..."`` with times in seconds, the first at 0, strictly
increasing; ``x_c*(t) = X_i`` on ``[T_i, T_{i+1})``. A bare number means a constant reference.
Example, Fig. 4.10: ``"0:0.5,5:-0.5,10:0"``.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.core.params import ParameterError

__all__ = ["Schedule", "StackedSchedule", "parse_schedule"]


@dataclass(frozen=True, slots=True)
class Schedule:
    """``x_c*(t)`` as breakpoints ``times`` (first 0) and ``values``."""

    times: tuple[float, ...] = (0.0,)
    values: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        if len(self.times) != len(self.values) or not self.times:
            raise ParameterError("x_ref", "needs as many times as values, at least one")
        for t, x in zip(self.times, self.values, strict=True):
            if not (math.isfinite(t) and math.isfinite(x)):
                raise ParameterError("x_ref", f"non-finite entry {t!r}:{x!r}")
        if self.times[0] != 0.0:
            raise ParameterError("x_ref", f"the first time must be 0, got {self.times[0]!r}")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ParameterError("x_ref", "times must be strictly increasing")

    @classmethod
    def constant(cls, value: float) -> Schedule:
        """``x_c*(t) = value``."""
        return cls((0.0,), (float(value),))

    def __call__(self, t: float) -> float:
        """``x_c*(t)``."""
        if len(self.times) == 1:
            return self.values[0]
        return self.values[max(0, bisect.bisect_right(self.times, t) - 1)]

    def max_abs(self) -> float:
        """Largest ``|x_c*|`` of the schedule."""
        return max(abs(v) for v in self.values)

    def __str__(self) -> str:
        return ",".join(f"{t:g}:{x:g}" for t, x in zip(self.times, self.values, strict=True))


class StackedSchedule:
    """The schedules of a batch of runs: ``x_c*`` of every run at ``(B,)`` times, as a ``(B,)`` array.

    Has the :class:`Schedule` attributes the loop reads: ``times`` (one breakpoint when every run's
    reference is constant) and ``values[0]`` (the ``(B,)`` initial references).
    """

    def __init__(self, schedules: Sequence[Schedule]) -> None:
        self.schedules = tuple(schedules)
        constant = all(len(s.times) == 1 for s in self.schedules)
        self.times: tuple[float, ...] = (0.0,) if constant else tuple(
            sorted({t for s in self.schedules for t in s.times}))
        self.values = (np.array([s.values[0] for s in self.schedules]),)

    def __call__(self, t: Any) -> np.ndarray:
        """``x_c*`` of run ``i`` at ``t[i]``."""
        t = np.broadcast_to(np.asarray(t, dtype=float), (len(self.schedules),))
        return np.array([s(float(ti)) for s, ti in zip(self.schedules, t, strict=True)])

    def max_abs(self) -> float:
        """Largest ``|x_c*|`` of any run."""
        return max(s.max_abs() for s in self.schedules)


def parse_schedule(text: str) -> Schedule:
    """Parse ``"0:0.5,5:-0.5,10:0"`` or a bare number; raises :class:`ParameterError` (field ``x_ref``)."""
    text = text.strip()
    if not text:
        raise ParameterError("x_ref", "empty schedule")
    try:
        if ":" not in text:
            return Schedule.constant(float(text))
        times, values = [], []
        for part in text.split(","):
            t_text, x_text = part.split(":")
            times.append(float(t_text))
            values.append(float(x_text))
    except ValueError as exc:
        raise ParameterError("x_ref", f"malformed schedule {text!r}: expected 'T:X,T:X,...' "
                             "(e.g. '0:0.5,5:-0.5,10:0')") from exc
    return Schedule(tuple(times), tuple(values))
