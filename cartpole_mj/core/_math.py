"""Scalar/array arithmetic shared by the pure control laws.

The control laws are written once and evaluated either on Python floats (the single-run loop and
the rig, where ``math`` is several times faster than numpy on scalars) or on numpy arrays (the batch
engine, one call per control step for a whole batch). These helpers dispatch on the argument type.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["absval", "cos", "guard_denominator", "isfinite", "sin", "sqrt", "wrap_angle"]


def sin(x: Any) -> Any:
    """``sin`` for floats (math) or arrays (numpy)."""
    return math.sin(x) if type(x) is float else np.sin(x)


def cos(x: Any) -> Any:
    """``cos`` for floats (math) or arrays (numpy)."""
    return math.cos(x) if type(x) is float else np.cos(x)


def sqrt(x: Any) -> Any:
    """``sqrt`` for floats (math) or arrays (numpy)."""
    return math.sqrt(x) if type(x) is float else np.sqrt(x)


def absval(x: Any) -> Any:
    """``abs`` for floats or arrays."""
    return abs(x) if type(x) is float else np.abs(x)


def isfinite(x: Any) -> Any:
    """``isfinite`` for floats (math) or arrays (numpy)."""
    return math.isfinite(x) if type(x) is float else np.isfinite(x)


_TWO_PI = 2.0 * math.pi


def wrap_angle(theta: Any) -> Any:
    """Wrap an angle to (-pi, pi], the interval the selector's angle gates are stated on."""
    if type(theta) is float:
        w = math.remainder(theta, _TWO_PI)  # in [-pi, pi], one C call
        return math.pi if w == -math.pi else w
    t = np.asarray(theta, dtype=float)
    w = np.mod(t + np.pi, _TWO_PI)
    w = np.where(w <= 0.0, w + _TWO_PI, w)
    return w - np.pi


def guard_denominator(den: Any, eps: float) -> tuple[Any, Any]:
    """Keep a denominator away from zero.

    Returns ``(den_safe, hit)``: where ``|den| < eps`` the denominator is replaced by
    ``eps`` with the sign of ``den`` (``+eps`` at exactly zero or for NaN) and ``hit`` is true, so the
    caller never divides by (almost) zero and can record the event.
    """
    if type(den) is float:
        if abs(den) >= eps:
            return den, False
        return (-eps if den < 0.0 else eps), True
    d = np.asarray(den, dtype=float)
    hit = ~(np.abs(d) >= eps)
    safe = np.where(hit, np.where(d < 0.0, -eps, eps), d)
    return safe, hit
