"""What the loggers and figures need to know about a run besides its columns.

:class:`LogMeta` holds the nominal pendulum, the swing-up target and the track, and is built from a
trajectory's metadata (``Trajectory.meta["config"]``, as written by
:func:`cartpole_mj.compose.simulate.simulate`)
or given directly (the rig). The homoclinic orbit (4.6)/(6.9) and the phase-portrait coordinates are
computed here so that rerun and matplotlib draw the same curves.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.core.coords import ExplicitState, to_implicit
from cartpole_mj.core.params import THESIS_G, THESIS_L, SwingUpGains

__all__ = ["EVENTS_ENTITY", "MODE_ENTITY", "TIMELINE", "LogMeta", "homoclinic_orbit", "implicit_columns",
"phase_theta"]

TIMELINE = "time"
"""The recordings' timeline (simulated time [s])."""
MODE_ENTITY = "mode"
"""Entity of the selector's mode lane."""
EVENTS_ENTITY = "events"
"""Entity of the selector's switch log."""


@dataclass(frozen=True)
class LogMeta:
    """Metadata of a run for logging and figures.

    Attributes
    ----------
    l, g : nominal pendulum length [m] and gravity [m/s^2] (energies, maps to implicit coordinates).
    kc : swing-up gain of the new energy (4.5).
    Ebar_star : target energy ``Ebar*`` (4.7).
    track_half_length : the cart moves in ``[-track_half_length, +track_half_length]`` [m].
    phase_center : centre of the explicit phase portrait's ``theta`` window ``(c - pi, c + pi]``:
        ``pi`` for runs that start hanging (the homoclinic orbit spans the window), ``0`` for
        stabiliser-only runs.
    title : run name shown in the viewer and on figures.
    """

    l: float = THESIS_L
    g: float = THESIS_G
    kc: float = SwingUpGains().kc
    Ebar_star: float = SwingUpGains().Ebar_star
    track_half_length: float = 1.5
    phase_center: float = math.pi
    title: str = "cartpole-mj"

    @classmethod
    def from_trajectory(cls, meta: Mapping[str, Any], title: str | None = None) -> LogMeta:
        """From ``Trajectory.meta`` (the ``config`` entry of :meth:`RunConfig.to_dict`); missing
        entries keep their defaults, so a rig trajectory with partial metadata works too."""
        config = meta.get("config", {}) or {}
        nominal = config.get("nominal") or config.get("plant_params") or {}
        swingup = config.get("swingup") or {}
        plant = config.get("plant_params") or {}
        default = cls()
        center = 0.0 if config.get("mode") == "stabilizer" else math.pi
        return cls(
            l=float(nominal.get("l", default.l)),
            g=float(nominal.get("g", default.g)),
            kc=float(swingup.get("kc", default.kc)),
            Ebar_star=float(swingup.get("Ebar_star", default.Ebar_star)),
            track_half_length=float(plant.get("track_half_length", default.track_half_length)),
            phase_center=float(meta.get("phase_center", center)),
            title=title or str(meta.get("title", default.title)),
        )


def phase_theta(theta: np.ndarray, center: float) -> np.ndarray:
    """``theta`` wrapped into the window ``[center - pi, center + pi)`` of the phase portrait."""
    return np.mod(np.asarray(theta, dtype=float) - center + math.pi, 2.0 * math.pi) + center - math.pi


def homoclinic_orbit(meta: LogMeta, n: int = 401) -> dict[str, np.ndarray]:
    """The homoclinic orbit (4.6) ``1/2 l^2 theta_dot^2 = g l (1 - cos theta)``, ``x_c_dot = 0``.

    Returns the closed curve in the three phase planes: ``theta``/``theta_dot`` over the window of
    :attr:`LogMeta.phase_center`, and its image (6.9) ``x_p``/``x_p_dot``, ``y_p``/``y_p_dot`` under
    the maps of EQUATIONS.md section 4. Each array has ``2 n`` points (upper branch, then lower).
    """
    c = meta.phase_center
    th = np.linspace(c - math.pi, c + math.pi, n)
    w = np.sqrt(np.maximum(2.0 * meta.g * (1.0 - np.cos(th)) / meta.l, 0.0))
    theta = np.concatenate([th, th[::-1]])
    theta_dot = np.concatenate([w, -w[::-1]])
    zeros = np.zeros_like(theta)
    imp = to_implicit(ExplicitState(theta, zeros, theta_dot, zeros), meta.l)
    return {"theta": theta, "theta_dot": theta_dot, "x_p": imp.x_p, "x_p_dot": imp.x_p_dot,
            "y_p": imp.y_p, "y_p_dot": imp.y_p_dot}


def implicit_columns(columns: Mapping[str, np.ndarray], l: float) -> dict[str, np.ndarray]:
    """``x_p, y_p, x_p_dot, y_p_dot`` of the recorded explicit state via ``coords.to_implicit``."""
    x = ExplicitState(np.asarray(columns["theta"], dtype=float), np.asarray(columns["x_c"], dtype=float),
                      np.asarray(columns["theta_dot"], dtype=float),
                      np.asarray(columns["x_c_dot"], dtype=float))
    imp = to_implicit(x, l)
    return {"x_p": np.asarray(imp.x_p), "y_p": np.asarray(imp.y_p),
            "x_p_dot": np.asarray(imp.x_p_dot), "y_p_dot": np.asarray(imp.y_p_dot)}
