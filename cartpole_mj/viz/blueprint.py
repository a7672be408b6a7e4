"""Default rerun blueprint: time series, phase portraits, selector mode lane, animated cart-pole.

Layout (left: signals over time; right: geometry)::

    +---------------------------+------------------------------------+
    | states + x_c*             | cart-pole on the track (3D)        |
    | E, Ebar, Ebar - Ebar*     +------------+-----------+-----------+
    | U, Hd                     | theta plane| x_p plane | y_p plane |
    | v, v_bar, force           +------------+-----------+-----------+
    | selector mode lane        | switch events (text log)           |
    +---------------------------+------------------------------------+

Phase portraits show every trail strip up to the time cursor (a growing portrait) and the
homoclinic orbit (4.6)/(6.9) as a static reference.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from .rerun_log import EVENTS_ENTITY, MODE_ENTITY, TIMELINE

__all__ = ["default_blueprint"]


def _up_to_cursor() -> rrb.VisibleTimeRange:
    return rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                end=rrb.TimeRangeBoundary.cursor_relative())


def default_blueprint() -> rrb.Blueprint:
    """The layout sketched in the module docstring."""
    series = rrb.Vertical(
        rrb.TimeSeriesView(name="states theta, theta_dot, x_c, x_c_dot and x_c*",
                           contents=["/state", "/reference/x_c_ref"]),
        rrb.TimeSeriesView(name="energies E (4.4), Ebar (4.5), Ebar - Ebar*, Ebar*",
                           contents=["/energy", "/reference/Ebar_star"]),
        rrb.TimeSeriesView(name="storage U (4.7) and Hd (stabiliser)", origin="/storage"),
        rrb.TimeSeriesView(name="inputs v, v_bar, force", origin="/input"),
        rrb.StateTimelineView(name="selector mode", origin=f"/{MODE_ENTITY}"),
        row_shares=[3, 3, 2, 3, 1],
    )
    phases = rrb.Horizontal(
        rrb.Spatial2DView(name="(theta, theta_dot)", origin="/phase/theta", time_ranges=_up_to_cursor()),
        rrb.Spatial2DView(name="(x_p, x_p_dot)", origin="/phase/x_p", time_ranges=_up_to_cursor()),
        rrb.Spatial2DView(name="(y_p, y_p_dot)", origin="/phase/y_p", time_ranges=_up_to_cursor()),
    )
    geometry = rrb.Vertical(
        rrb.Spatial3DView(name="cart-pole", origin="/cartpole"),
        phases,
        rrb.TextLogView(name="selector switches", origin=f"/{EVENTS_ENTITY}"),
        row_shares=[3, 3, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(series, geometry, column_shares=[1, 1]), collapse_panels=True)
