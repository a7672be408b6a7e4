"""Default rerun blueprint: one unit per time-series panel, phase portraits with axes, mode lane,
switch log and a large animated cart-pole.

Layout (left: signals over time; right: geometry), checked in rerun's web viewer at 1280x720,
1440x900 and 1920x1080 (``tests/viz/test_viewer_browser.py`` renders it in headless Chromium;
``experiments/viewer_screenshots.py`` makes the screenshots of ``docs/guide/viewer.md``)::

    +------------------------------------------+----------------------------------+
    | theta [rad]   | x_c, x_c* [m]  | force [N] | cart-pole on the track (2-D side |
    |               |                |           | view, bounds fitted to track, l) |
    |---------------+----------------+-----------+----------------------------------+
    | theta_dot     | x_c_dot, v_bar | U [a.u.]  | (theta, theta_dot) [rad],[rad/s] |
    | [rad/s]       | [m/s]          |           |   with axes, ticks, scale        |
    |---------------+----------------+-----------+----------------+-----------------+
    | energies      | v [m/s^2]      | Hd [a.u.] | (x_p, x_p_dot) | (y_p, y_p_dot)  |
    | [J/kg]        |                |           |   [m], [m/s]   |   [m], [m/s]    |
    +------------------------------------------+----------------+-----------------+
    | selector mode lane (whole width)                                            |
    +-----------------------------------------------------------------------------+
    | switch log (time, message)                                                  |
    +-----------------------------------------------------------------------------+

Every panel holds one unit, named in its title and in every series name
(:data:`cartpole_mj.viz.rerun_log.PLOTS`). Swing-up is orange and the stabiliser blue everywhere:
the mode lane, the phase trails and their state markers, the pole's tip, the switch messages.
The cart-pole is drawn as a 2-D side view (``side``) whose bounds are the track and the pole's reach
(:func:`cartpole_mj.viz.rerun_log.side_view_bounds`): the web viewer honours a 2-D view's bounds
(it ignored a 3-D view's camera, which drew the pendulum 50 px tall at 1440x900), and the motion
is planar. The 3-D entities (``cartpole``) stay in the file for a 3-D view a user opens.
Phase portraits show every trail strip up to the time cursor (a growing portrait), the homoclinic
orbit (4.6)/(6.9) (grey) and drawn axes with tick labels in physical units; their velocity axis is
drawn at the scale written in the portrait (:func:`cartpole_mj.viz.rerun_log.phase_velocity_scale`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import rerun.blueprint as rrb

from cartpole_mj.viz.layout import PHASE_UNITS, PLOTS, SIDE_ENTITY, phase_view_bounds, side_view_bounds
from cartpole_mj.viz.meta import EVENTS_ENTITY, MODE_ENTITY, TIMELINE, LogMeta

__all__ = [
    "CARTPOLE_VIEW",
    "COLUMN_SHARES",
    "RIGHT_ROW_SHARES",
    "ROW_SHARES",
    "SERIES_COLUMNS",
    "axis_range",
    "default_blueprint",
    "panel_contents",
]

COLUMN_SHARES = [1.45, 1.0]
"""Widths of the signals (left) and the geometry (right)."""
ROW_SHARES = [7.0, 1.55, 1.95]
"""Heights of the signals and geometry, the mode lane and the switch log, which span the whole
width (at 1280x720 the lane shows its bar and labels, the log its header and two full rows)."""
RIGHT_ROW_SHARES = [1.3, 1.1, 1.0]
"""Heights of the cart-pole side view, the ``theta`` portrait and the ``x_p``/``y_p`` portraits."""
SERIES_COLUMNS = (("plot/angle", "plot/rate", "plot/energy"),
                  ("plot/position", "plot/speed", "plot/accel"),
                  ("plot/force", "plot/U", "plot/Hd"))
"""The three columns of time-series panels (pendulum; cart and its commands; force and storages):
three rows leave each plot tall enough for several labelled ticks at 1280x720."""
CARTPOLE_VIEW = "cart-pole on the track (side view, x_c [m])"
"""Name of the cart-pole view."""
PHASE_TITLES = {
    "phase/theta": "homoclinic orbit (4.6), trail to the cursor",
    "phase/x_p": "orbit (6.9)",
    "phase/y_p": "orbit (6.9)",
}


def _up_to_cursor() -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                end=rrb.TimeRangeBoundary.cursor_relative())


def panel_contents(entity: str) -> list[str]:
    """Entity paths a time-series panel shows: its series and its references (same unit)."""
    return [f"/{entity}/**", *(f"/{ref}" for ref in PLOTS[entity].references)]


LABEL_PX = 22.0
"""Smallest spacing [px] of two labelled ticks on a value axis (rerun's plots, egui_plot, label only
the power-of-ten grid lines that are at least about this far apart)."""
PLOT_PX = 105.0
"""Height [px] of a time-series plot (inside its view) at the smallest checked size, 1280x720."""


def axis_range(lo: float, hi: float, plot_px: float = PLOT_PX) -> tuple[float, float] | None:
    """A value-axis range for data in ``[lo, hi]`` on which the plot labels at least two ticks.

    ``None`` when rerun's automatic range already does (some power-of-ten step ``s`` has two
    multiples inside the range and ``plot_px * s / span >= LABEL_PX``); otherwise the data range
    widened to the nearest multiples of the finest step that then gets labelled (e.g. ``theta`` in
    ``[0.9, 6.3]`` rad is drawn on ``[0, 10]``, labelled 0 and 10; ``x_c`` in ``[-0.23, 0.51]`` m on
    ``[-1, 1]``), plus 6 % on each side so that the end labels are drawn. The data are never
    rescaled.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return None
    if hi - lo < 1e-12 * max(1.0, abs(lo), abs(hi)):
        pad = 0.5 * max(abs(lo), 1.0)
        lo, hi = lo - pad, hi + pad
    span = (hi - lo) * 1.1  # rerun adds a margin
    k = math.floor(math.log10(hi - lo)) - 1
    while True:
        step = 10.0 ** k
        if plot_px * step / span >= LABEL_PX:
            if math.floor(hi / step) - math.ceil(lo / step) >= 1:
                return None  # two labelled multiples already inside
            a, b = math.floor(lo / step) * step, math.ceil(hi / step) * step
            if b - a < 1.5 * step:  # one multiple at most: widen to two
                b = a + step if (hi - a) <= step else b
                a = min(a, b - step)
            margin = 0.06 * (b - a)  # a label exactly on the plot's edge is not drawn
            if plot_px * step / (b - a + 2 * margin) >= LABEL_PX:
                return (a - margin, b + margin)
        k += 1


def _series(entity: str, data_range: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
    # a legend only where a panel has several series (the title names a single one and its unit);
    # on the right: the interesting part of a run (swing-up, switch) is on the left; the energies
    # rise from -2 g l to about Ebar*, so their legend sits at the bottom
    plot = PLOTS[entity]
    several = len(plot.columns) + len(plot.references) > 1
    corner = "RightBottom" if entity == "plot/energy" else "RightTop"
    fitted = axis_range(*data_range) if data_range is not None else None
    return rrb.TimeSeriesView(name=plot.title, origin=f"/{entity}", contents=panel_contents(entity),
                              plot_legend=rrb.PlotLegend(corner, visible=several),
                              axis_y=rrb.ScalarAxis(range=fitted) if fitted is not None else None)


def _phase(entity: str) -> rrb.Spatial2DView:
    h = PHASE_UNITS[entity][0]  # the vertical axis is named inside the view (above its frame)
    x_range, y_range = phase_view_bounds(entity)
    return rrb.Spatial2DView(name=f"{h}: {PHASE_TITLES[entity]}", origin=f"/{entity}",
                             time_ranges=_up_to_cursor(),
                             visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range))


def default_blueprint(ranges: Mapping[str, tuple[float, float]] | None = None,
                      meta: LogMeta | None = None) -> rrb.Blueprint:
    """The layout sketched in the module docstring.

    Parameters
    ----------
    ranges : mapping, optional
        Data range ``(min, max)`` of each :data:`~cartpole_mj.viz.rerun_log.PLOTS` panel
        (:func:`~cartpole_mj.viz.rerun_log.plot_ranges`); a panel whose automatic value axis would
        show fewer than two labelled ticks gets the range of :func:`axis_range`. Without it (a
        live run) rerun fits the axes.
    meta : LogMeta, optional
        The run's pendulum and track, to which the cart-pole view is fitted
        (:func:`~cartpole_mj.viz.rerun_log.side_view_bounds`); the thesis defaults when ``None``.
    """
    ranges = ranges or {}
    series = rrb.Horizontal(*(rrb.Vertical(*(_series(e, ranges.get(e)) for e in column))
                              for column in SERIES_COLUMNS))
    x_range, y_range = side_view_bounds(meta if meta is not None else LogMeta())
    cartpole = rrb.Spatial2DView(name=CARTPOLE_VIEW, origin=f"/{SIDE_ENTITY}",
                                 visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range))
    geometry = rrb.Vertical(
        cartpole,
        _phase("phase/theta"),
        rrb.Horizontal(_phase("phase/x_p"), _phase("phase/y_p")),
        row_shares=RIGHT_ROW_SHARES,
    )
    return rrb.Blueprint(rrb.Vertical(
        rrb.Horizontal(series, geometry, column_shares=COLUMN_SHARES),
        rrb.StateTimelineView(name="selector mode (orange swing-up, blue stabiliser)",
                              origin=f"/{MODE_ENTITY}"),
        # time and message only: with the entity path and level columns the message is cut off
        rrb.TextLogView(name="selector switches", origin=f"/{EVENTS_ENTITY}",
                        columns=rrb.TextLogColumns(text_log_columns=["Body"])),
        row_shares=ROW_SHARES,
    ), collapse_panels=True)
