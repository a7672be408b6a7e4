"""The default layout's geometry: the time-series panels (one unit each), the phase portraits' and the
cart-pole side view's bounds. Pure (no rerun): :mod:`.blueprint` arranges the views from it and
:mod:`.rerun_log` logs the entities it names."""

from __future__ import annotations

from typing import NamedTuple

from cartpole_mj.viz.meta import LogMeta

__all__ = [
    "EBAR_STAR_ENTITY",
    "PHASE_ASPECT",
    "PHASE_MARGIN",
    "PHASE_UNITS",
    "PLOTS",
    "SIDE_CART_HALF",
    "SIDE_ENTITY",
    "X_REF_ENTITY",
    "Plot",
    "phase_view_bounds",
    "side_view_bounds",
]

X_REF_ENTITY = "reference/x_c_ref"
"""``x_c*``: logged where it changes (and at block ends), drawn as a step line."""
EBAR_STAR_ENTITY = "reference/Ebar_star"
"""``Ebar*``: logged where it changes (the adaptive target), drawn with the energies."""


class Plot(NamedTuple):
    """One time-series panel of the default blueprint: one unit, its series (trajectory columns)."""

    title: str
    unit: str
    columns: tuple[str, ...]
    references: tuple[str, ...] = ()
    """Reference entities drawn in the same panel (same unit)."""


PLOTS: dict[str, Plot] = {
    "plot/angle": Plot("angle theta [rad]", "rad", ("theta",)),
    "plot/rate": Plot("rate theta_dot [rad/s]", "rad/s", ("theta_dot",)),
    "plot/position": Plot("cart x_c, x_c* [m]", "m", ("x_c",), (X_REF_ENTITY,)),
    "plot/speed": Plot("x_c_dot, v_bar [m/s]", "m/s", ("x_c_dot", "v_bar")),
    "plot/energy": Plot("energies [J/kg]", "J/kg", ("E", "Ebar", "Ebar_error"),
                        (EBAR_STAR_ENTITY,)),
    "plot/U": Plot("storage U [a.u.]", "a.u.", ("U",)),
    "plot/Hd": Plot("storage Hd [a.u.]", "a.u.", ("Hd",)),
    "plot/accel": Plot("input v [m/s^2]", "m/s^2", ("v",)),
    "plot/force": Plot("force [N]", "N", ("force",)),
}
"""Display entity -> panel (titles short enough for a 1280x720 viewport: E (4.4), Ebar (4.5),
Ebar - Ebar* and Ebar* are the energies; U is the swing-up storage (4.7), Hd the stabiliser's,
logged while it is active; v the virtual input, the commanded cart acceleration; v_bar the held
velocity command; force the actuator's). Each series is its own entity ``plot/<panel>/<column>``
holding the rows of its min and max in every
:data:`cartpole_mj.viz.rerun_log.DISPLAY_PERIOD` (an envelope: peaks and steps survive, a 30-s run
at 1 kHz keeps about 1/10 of its rows); the full-rate data stay in
:data:`cartpole_mj.viz.rerun_log.SERIES`."""

PHASE_UNITS: dict[str, tuple[str, str]] = {
    "phase/theta": ("theta [rad]", "theta_dot [rad/s]"),
    "phase/x_p": ("x_p [m]", "x_p_dot [m/s]"),
    "phase/y_p": ("y_p [m]", "y_p_dot [m/s]"),
}
"""Axis titles (with units) drawn in each phase portrait."""
PHASE_ASPECT: dict[str, float] = {"phase/theta": 2.2, "phase/x_p": 1.4, "phase/y_p": 1.4}
"""Width / height of the homoclinic orbit as drawn in each phase portrait. The velocity axis is
drawn at a scale (:func:`phase_velocity_scale`, stated in the view's title and by its tick labels,
which are in physical units) because the raw planes are 3 to 9 times taller than wide (e.g. ``x_p``
spans 1 m, ``x_p_dot`` 9 m/s)."""

PHASE_MARGIN = 0.12
"""Margin of the drawn axes around the homoclinic orbit's box, as a fraction of its width and height
(none on the ``theta`` axis, which spans its window)."""


def phase_view_bounds(entity: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(x_range, y_range)`` of a phase portrait's view (in the drawing's units, see
    :func:`phase_transform`): the axes' frame with room for the tick labels (left, below) and the
    scale line (above)."""
    half_w = 0.5 * (1.0 + (0.0 if entity == "phase/theta" else 2.0 * PHASE_MARGIN))
    half_h = 0.5 / PHASE_ASPECT[entity] * (1.0 + 2.0 * PHASE_MARGIN)
    box_h = 2.0 * half_h
    return (-half_w - 0.16, half_w + 0.06), (-half_h - 0.26 * box_h, half_h + 0.36 * box_h)


SIDE_ENTITY = "side"
"""Origin of the 2-D side view of the cart-pole; its drawing is under ``side/world`` (``y`` up)."""
SIDE_CART_HALF = (0.08, 0.04)
"""Half width and half height [m] of the cart as drawn (as the 3-D ``cartpole/cart/body``)."""


def side_view_bounds(meta: LogMeta) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(x_range, y_range)`` [m] of the side view (view coordinates: ``y`` points down, the drawing
    under ``side/world`` is mirrored): the track ``[-track_half_length, +track_half_length]`` with
    its limit labels, and the pole's reach ``[-l, +l]`` (hanging to upright) with the tip's disc.

    The margins are small, so the viewer's fit (the whole range shown, aspect kept) scales the
    cart-pole to the tile's height (or width, for a long track and a short pole): the pendulum is
    drawn as large as the tile allows at every viewport size.
    """
    half, l = meta.track_half_length, meta.l
    x_half = 1.06 * half + SIDE_CART_HALF[0]
    # below the track: the tick labels (about 0.07 half-lengths at the smallest size)
    down = max(l + 0.06 * l, SIDE_CART_HALF[1] + 0.1 * half)
    up = max(l + 0.08 * l, SIDE_CART_HALF[1] + 0.02)
    return (-x_half, x_half), (-up, down)
