"""Default rerun blueprint: time series, phase portraits, selector mode lane, animated cart-pole.

Layout (left: signals over time; right: geometry), checked in rerun's web viewer at 1440x900 and
1920x1080 (``tests/viz/test_viewer_browser.py`` renders it in headless Chromium)::

    +------------------------------+--------------------------------+
    | states + x_c*                | cart-pole on the track (3D)    |
    | E, Ebar, Ebar - Ebar*        +--------------------------------+
    | U, Hd                        | (theta, theta_dot)             |
    | v, v_bar, force              +----------------+---------------+
    |                              | (x_p, x_p_dot) | (y_p, y_p_dot)|
    | selector mode lane           +----------------+---------------+
    |                              | switch events (text log)       |
    +------------------------------+--------------------------------+

Swing-up is orange and the stabiliser blue everywhere: the mode lane, the phase trails and their
state markers, the pole's tip. Phase portraits show every trail strip up to the time cursor (a
growing portrait) and the homoclinic orbit (4.6)/(6.9) (grey) as a static reference; their
velocity axes are drawn scaled (:func:`cartpole_mj.viz.rerun_log.phase_velocity_scale`) so that
each portrait has about the shape of its tile (:data:`cartpole_mj.viz.rerun_log.PHASE_ASPECT`).
"""

from __future__ import annotations

import rerun.blueprint as rrb

from cartpole_mj.viz.meta import EVENTS_ENTITY, MODE_ENTITY, TIMELINE

__all__ = ["SERIES_ROW_SHARES", "default_blueprint"]

SERIES_ROW_SHARES = [3.0, 3.0, 2.2, 3.0, 1.5]
"""Heights of states, energies, storage, inputs and the mode lane (the lane needs ~1/8 of the
height to show its bar and labels at 1440x900)."""


def _up_to_cursor() -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                end=rrb.TimeRangeBoundary.cursor_relative())


def _series(name: str, **where) -> rrb.TimeSeriesView:
    # legends top right: the interesting part of a run (swing-up, switch) is on the left
    return rrb.TimeSeriesView(name=name, plot_legend=rrb.PlotLegend("RightTop"), **where)


def _phase(name: str, origin: str) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(name=name, origin=origin, time_ranges=_up_to_cursor())


def default_blueprint() -> rrb.Blueprint:
    """The layout sketched in the module docstring."""
    series = rrb.Vertical(
        _series("states theta, theta_dot, x_c, x_c_dot and x_c*", contents=["/state", "/reference/x_c_ref"]),
        _series("energies E (4.4), Ebar (4.5), Ebar - Ebar*, Ebar*",
                contents=["/energy", "/reference/Ebar_star"]),
        _series("storage U (4.7) and Hd (stabiliser)", origin="/storage"),
        _series("inputs v, v_bar, force", origin="/input"),
        rrb.StateTimelineView(name="selector mode (orange swing-up, blue stabiliser)",
                              origin=f"/{MODE_ENTITY}"),
        row_shares=SERIES_ROW_SHARES,
    )
    cartpole = rrb.Spatial3DView(
        name="cart-pole", origin="/cartpole",
        eye_controls=rrb.EyeControls3D(kind="Orbital", position=[0.0, -1.7, 0.45],
                                       look_target=[0.0, 0.0, 0.2], eye_up=[0.0, 0.0, 1.0]))
    geometry = rrb.Vertical(
        cartpole,
        _phase("(theta, theta_dot): trail up to the cursor, homoclinic orbit (4.6)", "/phase/theta"),
        rrb.Horizontal(_phase("(x_p, x_p_dot), orbit (6.9)", "/phase/x_p"),
                       _phase("(y_p, y_p_dot), orbit (6.9)", "/phase/y_p")),
        # time and message only: with the entity path and level columns the message is cut off
        rrb.TextLogView(name="selector switches", origin=f"/{EVENTS_ENTITY}",
                        columns=rrb.TextLogColumns(text_log_columns=["Body"])),
        row_shares=[2.2, 3.0, 3.0, 1.4],
    )
    return rrb.Blueprint(rrb.Horizontal(series, geometry, column_shares=[1.1, 1.0]), collapse_panels=True)
