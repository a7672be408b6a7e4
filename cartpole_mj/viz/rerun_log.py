"""Log runs to rerun (rerun-sdk 0.41): whole trajectories column-wise, or live as a Recorder sink.

Entity layout (the default blueprint of :mod:`.blueprint` arranges it):

====================  ===========================================================================
``state``             theta, theta_dot, x_c, x_c_dot (one Scalars instance each, every row)
``reference/x_c_ref`` ``x_c*`` (step line, logged where it changes); ``reference/Ebar_star``
``energy``            ``E`` (4.4), ``Ebar`` (4.5), ``Ebar - Ebar*``
``storage/U``         swing-up storage (4.7), every row
``storage/Hd``        ``Hd`` of the stabiliser, rows where it is active
``input``             ``v`` (virtual input), ``v_bar`` (held velocity command), actuator force
``plot/<panel>/<s>``  the same series for display, one unit per panel (:data:`PLOTS`), decimated to
                      the rows holding each series' min and max in every :data:`DISPLAY_PERIOD`
``mode``              selector mode lane (StateChange + StateConfiguration)
``events``            one TextLog per switch, with the state at that instant
``phase/theta/axes``  ``(theta, theta_dot)``: homoclinic_orbit (4.6), trail, state (marker), and the
                      drawn axes (``frame``: axis lines, ticks, tick labels in physical units)
``phase/x_p/axes``    ``(x_p, x_p_dot)``; ``phase/y_p/axes``: ``(y_p, y_p_dot)``; orbit (6.9)
``side/world``        side view of the cart-pole in 2-D (drawn by the default blueprint): track with
                      its limits and ticks in m, cart (translation) and pole (rotation) per row;
                      ``world`` mirrors ``y`` so that up is up (:func:`side_view_bounds`)
``cartpole``          the same in 3-D (for a 3-D view the user opens; not in the default layout)
====================  ===========================================================================

The full-rate entities (``state``, ``energy``, ``input``, ``storage``) keep every row of the run
(for :func:`cartpole_mj.viz.rrd_read.read_recording`, rerun's dataframe API, the native viewer);
the default blueprint draws the ``plot`` entities, and ``cartpole-mj view --web`` sends the browser
only those (:data:`FULL_RATE_ENTITIES` are left out of what it serves), so the web viewer ingests
about a tenth of the rows.
All series share the ``time`` timeline (seconds). Phase trails are short line strips logged at the
time they end; the blueprint shows every strip up to the time cursor, so the portrait grows with
time in the viewer. :class:`RerunLogger` holds only the state needed to join consecutive blocks
(last point, last mode), so streaming a long run keeps memory bounded.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from cartpole_mj.blocks.selector import MODE_NAMES, MODE_STABILIZE
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.energy import mechanical_energy, new_energy
from cartpole_mj.simulation.trajectory import Trajectory
from cartpole_mj.viz.layout import (
    EBAR_STAR_ENTITY,
    PHASE_ASPECT,
    PHASE_MARGIN,
    PHASE_UNITS,
    PLOTS,
    SIDE_CART_HALF,
    SIDE_ENTITY,
    X_REF_ENTITY,
    Plot,
    phase_view_bounds,
    side_view_bounds,
)
from cartpole_mj.viz.meta import (
    EVENTS_ENTITY,
    MODE_ENTITY,
    TIMELINE,
    LogMeta,
    homoclinic_orbit,
    implicit_columns,
    phase_theta,
)
from cartpole_mj.viz.web import NoDisplayError, has_display, viewer_executable

__all__ = [
    "APPLICATION_ID",
    "DISPLAY_PERIOD",
    "EBAR_STAR_ENTITY",
    "EVENTS_ENTITY",
    "FULL_RATE_ENTITIES",
    "HD_ENTITY",
    "MODE_ENTITY",
    "PHASE_ASPECT",
    "PHASE_LABEL_CLEAR",
    "PHASE_MARGIN",
    "PHASE_PLANES",
    "PHASE_UNITS",
    "PLOTS",
    "SERIES",
    "SERIES_NAMES",
    "SIDE_ENTITY",
    "TIMELINE",
    "UNITS",
    "X_REF_ENTITY",
    "NoDisplayError",
    "Plot",
    "RerunLogger",
    "envelope",
    "log_trajectory",
    "open_recording",
    "phase_extent",
    "phase_ticks",
    "phase_transform",
    "phase_velocity_scale",
    "phase_view_bounds",
    "series_name",
    "side_view_bounds",
]

APPLICATION_ID = "cartpole-mj"

SERIES: dict[str, tuple[str, ...]] = {
    "state": ("theta", "theta_dot", "x_c", "x_c_dot"),
    "energy": ("E", "Ebar", "Ebar_error"),
    "input": ("v", "v_bar", "force"),
    "storage/U": ("U",),
}
"""Full-rate entity -> trajectory columns logged at every row as one multi-instance ``Scalars`` (one
series per instance, named with its unit by ``SeriesLines``, :data:`SERIES_NAMES`): one time column
per group keeps the file and the cost small. Rows with a non-finite entry (the final row's commands)
are left out."""
HD_ENTITY = "storage/Hd"
"""``Hd`` of the stabiliser, logged only on rows where it is active."""
FULL_RATE_ENTITIES = (*SERIES, HD_ENTITY)
"""Entities holding every row of the run; not drawn by the default blueprint (the ``plot`` entities
show the same series) and not sent to the web viewer by ``cartpole-mj view --web``."""
UNITS: dict[str, str] = {
    "theta": "rad", "theta_dot": "rad/s", "x_c": "m", "x_c_dot": "m/s", "x_c_ref": "m",
    "E": "J/kg", "Ebar": "J/kg", "Ebar_error": "J/kg", "Ebar_star": "J/kg",
    "U": "a.u.", "Hd": "a.u.", "v": "m/s^2", "v_bar": "m/s", "force": "N",
}
"""Unit of each series. Energies are per unit pendulum mass (EQUATIONS.md section 1: J/kg = m^2/s^2);
the storages ``U`` (4.7) and ``Hd`` are gain-weighted sums of squares whose unit depends on the
gains, shown as arbitrary units (a.u.)."""
_LABELS = {"x_c_ref": "x_c*", "Ebar_error": "Ebar - Ebar*", "Ebar_star": "Ebar*"}


def series_name(column: str) -> str:
    """Legend name of a series: its symbol and unit, e.g. ``theta_dot [rad/s]``."""
    return f"{_LABELS.get(column, column)} [{UNITS[column]}]"


SERIES_NAMES: dict[str, list[str]] = {e: [series_name(c) for c in cols] for e, cols in SERIES.items()}
"""Series names of the full-rate entities (with units)."""


DISPLAY_PERIOD = 0.02
"""Bucket length [s] of the display envelope (at most 2 rows per bucket and series)."""

PHASE_PLANES: dict[str, tuple[str, str]] = {
    "phase/theta": ("theta_phase", "theta_dot"),
    "phase/x_p": ("x_p", "x_p_dot"),
    "phase/y_p": ("y_p", "y_p_dot"),
}
"""Phase-portrait entity -> (horizontal, vertical) column."""
_MODE_COLORS = {0: 0xE8A33DFF, 1: 0x3D8BE8FF}
"""swing-up orange, stabilise blue: the mode lane, the phase trails and markers, the event log."""
_SERIES_COLORS = {
    "theta": 0x1F77B4FF, "theta_dot": 0xFF7F0EFF, "x_c": 0x2CA02CFF, "x_c_dot": 0xD62728FF,
    "x_c_ref": 0x7F7F7FFF, "E": 0x9467BDFF, "Ebar": 0x8C564BFF, "Ebar_error": 0xE377C2FF,
    "U": 0x17BECFFF, "v": 0xBCBD22FF, "v_bar": 0x1F77B4FF, "force": 0xD62728FF,
    "Hd": 0x2CA02CFF, "Ebar_star": 0x7F7F7FFF,
}
_STRIPS_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE
_ORBIT_COLOR = 0x505050FF
_AXIS_COLOR = 0x8A8A8AFF
PHASE_LABEL_CLEAR = 0.12
"""Fraction of a phase portrait's frame height above its bottom edge where no velocity tick is
labelled: the horizontal axis' labels are drawn there (at 1440x900 they overlapped)."""


def _time(t: np.ndarray) -> rr.TimeColumn:
    """The ``time`` index of rows at ``t`` [s], rounded (not truncated) to nanoseconds."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


def phase_transform(meta: LogMeta) -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
    """``(scale, translation)`` (x, y) of the ``axes`` transform of each phase portrait.

    The drawing maps the homoclinic orbit's box (4.6)/(6.9) onto ``[-1/2, 1/2] x [-h/2, h/2]`` with
    ``h = 1 / PHASE_ASPECT`` and the velocity pointing up (2D views point ``+y`` down), whatever the
    pendulum: the views' bounds (:func:`phase_view_bounds`) need no run data. The logged points and
    the tick labels keep their physical units.
    """
    orbit = homoclinic_orbit(meta)
    out = {}
    for entity, (hx, vy) in PHASE_PLANES.items():
        h, v = orbit["theta" if hx == "theta_phase" else hx], orbit[vy]
        width, height = float(np.ptp(h)) or 1.0, float(np.ptp(v)) or 1.0
        sx = 1.0 / width
        sy = -1.0 / (PHASE_ASPECT[entity] * height)
        out[entity] = ((sx, sy), (-sx * 0.5 * float(h.min() + h.max()), -sy * 0.5 * float(v.min() + v.max())))
    return out


def phase_velocity_scale(meta: LogMeta) -> dict[str, float]:
    """The drawing scale of each phase portrait's velocity axis [s]: one velocity unit is drawn as
    long as this many position units (e.g. 1 rad/s as 0.16 rad), so that the homoclinic orbit
    (4.6)/(6.9) spans :data:`PHASE_ASPECT` (width / height). Written in the portrait."""
    return {e: abs(sy) / sx for e, ((sx, sy), _) in phase_transform(meta).items()}


def _nice_step(span: float, max_ticks: int) -> float:
    raw = span / max(max_ticks - 1, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    return next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw)


def phase_ticks(lo: float, hi: float, max_ticks: int = 5, angle: bool = False) -> list[tuple[float, str]]:
    """Tick positions and labels inside ``[lo, hi]``: a 1-2-2.5-5 step, or multiples of ``pi/2``
    labelled in ``pi`` when ``angle`` (e.g. ``0, pi/2, pi, 3pi/2, 2pi`` on the window ``(0, 2 pi]``)."""
    if angle:
        step = math.pi / 2 if (hi - lo) / (math.pi / 2) <= max_ticks else math.pi
        k0, k1 = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
        halves = round(step / (math.pi / 2))
        out = []
        for k in range(k0, k1 + 1):
            n = k * halves  # multiples of pi/2
            label = ("0" if n == 0 else ("-" if n < 0 else "") + (
                "pi" if abs(n) == 2 else f"{abs(n) // 2}pi" if n % 2 == 0 else
                "pi/2" if abs(n) == 1 else f"{abs(n)}pi/2"))
            out.append((k * step, label))
        return out
    step = _nice_step(hi - lo, max_ticks)
    k0, k1 = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
    digits = 0
    while digits < 6 and abs(round(step * 10 ** digits) - step * 10 ** digits) > 1e-6:
        digits += 1
    return [(k * step, f"{k * step:.{digits}f}" if k else "0") for k in range(k0, k1 + 1)]


def phase_extent(meta: LogMeta) -> dict[str, tuple[float, float, float, float]]:
    """``(x_lo, x_hi, v_lo, v_hi)`` of the drawn axes of each phase portrait: the homoclinic orbit's
    box (4.6)/(6.9) with a :data:`PHASE_MARGIN` (the ``theta`` window exactly)."""
    orbit = homoclinic_orbit(meta)
    out = {}
    for entity, (hx, vy) in PHASE_PLANES.items():
        h = orbit["theta" if hx == "theta_phase" else hx]
        v = orbit[vy]
        pad_v = PHASE_MARGIN * float(np.ptp(v)) or 1.0
        if hx == "theta_phase":
            x_lo, x_hi = meta.phase_center - math.pi, meta.phase_center + math.pi
        else:
            pad = PHASE_MARGIN * float(np.ptp(h)) or 0.1
            x_lo, x_hi = float(h.min()) - pad, float(h.max()) + pad
        out[entity] = (x_lo, x_hi, float(v.min()) - pad_v, float(v.max()) + pad_v)
    return out


def envelope(t: np.ndarray, y: np.ndarray, period: float) -> np.ndarray:
    """Rows that keep the shape of ``y(t)`` at a resolution of ``period`` [s]: in every bucket
    ``floor(t / period)`` the rows of the minimum and of the maximum, plus the first and last row
    (indices in time order; rows with a non-finite ``y`` are never chosen)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.flatnonzero(np.isfinite(y))
    if ok.size <= 2:
        return ok
    yk = y[ok]
    k = np.floor(t[ok] / period + 1e-9).astype(np.int64)  # non-decreasing: t is sorted
    starts = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]]))
    counts = np.diff(np.append(starts, yk.size))
    keep = [np.array([0, yk.size - 1])]
    for reduce in (np.minimum, np.maximum):
        hit = np.flatnonzero(yk == np.repeat(reduce.reduceat(yk, starts), counts))
        _, first = np.unique(k[hit], return_index=True)  # the first row of each bucket's extreme
        keep.append(hit[first])
    return ok[np.unique(np.concatenate(keep))]


_DEFAULT_LAYOUT: weakref.WeakSet = weakref.WeakSet()
"""Streams opened with the default blueprint: :func:`log_trajectory` replaces it with the same
layout fitted to the trajectory's values."""


def open_recording(path: str | Path | None = None, *, spawn: bool = False, title: str = APPLICATION_ID,
                   blueprint: Any = None, recording_id: str | None = None,
                   footer: bool = True, grpc_url: str | None = None,
                   meta: LogMeta | None = None) -> rr.RecordingStream:
    """A new recording stream writing to ``path`` (.rrd) and/or a spawned viewer.

    Parameters
    ----------
    path : str or Path, optional
        ``.rrd`` file to write (headless).
    spawn : bool
        Start a rerun viewer and stream to it live.
    title : str
        Recording name shown in the viewer.
    blueprint : rerun blueprint, optional
        Default layout (:func:`cartpole_mj.viz.blueprint.default_blueprint` when ``None``).
    recording_id : str, optional
        Fixed id (random by default, so several runs in one process stay distinct).
    footer : bool
        Write the ``.rrd`` footer (chunk manifest, for fast random access). The sink keeps one
        manifest entry per chunk in memory, so long streaming runs should pass ``False``.
    grpc_url : str, optional
        Also stream to this rerun server (``rerun+http://host:port/proxy``, e.g. the web viewer of
        :func:`cartpole_mj.viz.web.serve_web`).
    meta : LogMeta, optional
        The run's pendulum and track, for the default layout's cart-pole view (thesis defaults
        when ``None``).

    Raises
    ------
    NoDisplayError
        ``spawn`` without a display (the native viewer would fail to open and the run would
        wait for it); checked before anything is written.
    """
    import uuid

    from cartpole_mj.viz.blueprint import default_blueprint

    if spawn and not has_display():
        raise NoDisplayError("--spawn: no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the "
                             "native viewer cannot open; use --web to serve the web viewer, or --rerun "
                             "FILE.rrd and open it elsewhere")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id or str(uuid.uuid4()))
    bp = blueprint if blueprint is not None else default_blueprint(meta=meta)
    if blueprint is None:
        _DEFAULT_LAYOUT.add(rec)
    sinks: list[Any] = []
    if path is not None:
        sinks.append(rr.FileSink(str(path), write_footer=footer))
    if spawn:
        rr.spawn(connect=False, recording=rec, executable_path=viewer_executable())
        sinks.append(rr.GrpcSink())
    if grpc_url is not None:
        sinks.append(rr.GrpcSink(url=grpc_url))
    if sinks:
        rec.set_sinks(*sinks, default_blueprint=bp)
    rec.send_recording_name(title)
    return rec


def complete_columns(block: Mapping[str, np.ndarray], meta: LogMeta,
                     storages: Callable[[ExplicitState, Any], tuple[Any, Any]] | None = None
                     ) -> dict[str, np.ndarray]:
    """The block's columns (as float arrays) with what the logger draws and the block may lack:
    ``E`` (4.4), ``Ebar`` (4.5), ``U``/``Hd`` (from ``storages``), ``Ebar_error``, ``theta_phase``
    and the implicit coordinates."""
    cols = {k: np.asarray(v, dtype=float) for k, v in block.items()}
    x = ExplicitState(cols["theta"], cols["x_c"], cols["theta_dot"], cols["x_c_dot"])
    if "E" not in cols:
        cols["E"] = mechanical_energy(x.theta, x.theta_dot, x.x_c_dot, meta.l, meta.g)
    if "Ebar" not in cols:
        cols["Ebar"] = new_energy(x.theta, x.theta_dot, x.x_c_dot, meta.l, meta.g, meta.kc)
    if ("U" not in cols or "Hd" not in cols) and storages is not None:
        u, hd = storages(x, cols["x_c_ref"])
        cols.setdefault("U", np.broadcast_to(np.asarray(u, dtype=float), x.theta.shape))
        cols.setdefault("Hd", np.broadcast_to(np.asarray(hd, dtype=float), x.theta.shape))
    cols["Ebar_error"] = cols["Ebar"] - meta.Ebar_star
    cols["theta_phase"] = phase_theta(x.theta, meta.phase_center)
    cols.update(implicit_columns(cols, meta.l))
    return cols


def plot_ranges(cols: Mapping[str, np.ndarray], meta: LogMeta) -> dict[str, tuple[float, float]]:
    """Data range ``(min, max)`` of every :data:`PLOTS` panel (its series and references; ``Hd``
    where the stabiliser is active) over ``cols`` (:func:`complete_columns`); panels without finite
    data are left out."""
    active = np.asarray(cols["mode"]) == MODE_STABILIZE
    extra = {X_REF_ENTITY: cols.get("x_c_ref"), EBAR_STAR_ENTITY: np.array([meta.Ebar_star])}
    out = {}
    for entity, plot in PLOTS.items():
        parts = [np.asarray(cols[c])[active] if c == "Hd" else np.asarray(cols[c])
                 for c in plot.columns if c in cols]
        parts += [np.asarray(extra[r]) for r in plot.references if extra.get(r) is not None]
        values = np.concatenate([np.ravel(p) for p in parts]) if parts else np.empty(0)
        values = values[np.isfinite(values)]
        if values.size:
            out[entity] = (float(values.min()), float(values.max()))
    return out


class RerunLogger:
    """Column-wise rerun logging of a run, block by block.

    Call it with a block of columns (``dict`` name -> array, at least the ``RECORDED`` columns of
    :mod:`cartpole_mj.simulation.trajectory`); it is therefore usable as ``Recorder(sink=logger)`` for live
    streaming, and :func:`log_trajectory` calls it once with a whole trajectory. Columns missing
    from a block (``E``, ``Ebar``; ``U``/``Hd`` when ``storages`` is given) are computed here from
    :class:`LogMeta`.

    Parameters
    ----------
    rec : rerun.RecordingStream
        Where to log (file, viewer, memory).
    meta : LogMeta
        Nominal pendulum, ``Ebar*``, track.
    storages : callable, optional
        ``storages(x: ExplicitState, x_c_ref) -> (U, Hd)`` on arrays (e.g. ``ControlScheme.storages``)
        for streamed blocks, which carry no storage columns.
    animation_rate : float
        Rate [Hz] of the cart-pole animation and the phase markers (decimated from the rows).
    trail_period : float
        Duration [s] of one phase-trail strip.
    display_period : float
        Bucket [s] of the display envelope of the ``plot`` entities (:func:`envelope`).
    trail_point_period : float
        Spacing [s] of the points of the phase trails (every k-th row, k fixed by the first block's
        row period; each strip keeps its end rows): 200 points/s draw the same curves as 1000.
    """

    def __init__(self, rec: rr.RecordingStream, meta: LogMeta,
                 storages: Callable[[ExplicitState, Any], tuple[Any, Any]] | None = None,
                 animation_rate: float = 60.0, trail_period: float = 0.1,
                 display_period: float = DISPLAY_PERIOD, trail_point_period: float = 0.005) -> None:
        self.rec = rec
        self.meta = meta
        self.storages = storages
        self.animation_rate = animation_rate
        self.trail_period = trail_period
        self.display_period = display_period
        self.trail_point_period = trail_point_period
        self._stride: int | None = None
        self._last_mode: int | None = None
        self._last_phase_mode: int | None = None
        self._last_ref: float | None = None
        self._last_point: dict[str, tuple[float, float]] = {}
        self._next_anim_t = 0
        self._next_trail_t = 0
        self.rows = 0
        self._log_static()

    # -- static content --------------------------------------------------------------------------
    def _log_static(self) -> None:
        rec, meta = self.rec, self.meta
        for entity, names in SERIES.items():
            rec.log(entity, rr.SeriesLines(names=SERIES_NAMES[entity], colors=np.array(
                [_SERIES_COLORS[n] for n in names], dtype=np.uint32)), static=True)
        rec.log(X_REF_ENTITY, rr.SeriesLines(names=series_name("x_c_ref"), colors=_SERIES_COLORS["x_c_ref"],
                                             interpolation_mode="StepAfter"), static=True)
        rec.log(HD_ENTITY, rr.SeriesLines(names=series_name("Hd"), colors=_SERIES_COLORS["Hd"]), static=True)
        rec.log(EBAR_STAR_ENTITY, rr.SeriesLines(names=series_name("Ebar_star"),
                                                 colors=_SERIES_COLORS["Ebar_star"]), static=True)
        for entity, plot in PLOTS.items():
            for column in plot.columns:
                self._log_series_lines(f"{entity}/{column}", column)
        rec.log(MODE_ENTITY, rr.StateConfiguration(
            values=[MODE_NAMES[m] for m in sorted(MODE_NAMES)],
            colors=[_MODE_COLORS[m] for m in sorted(MODE_NAMES)]), static=True)
        orbit = homoclinic_orbit(meta)
        scales = phase_velocity_scale(meta)
        transforms = phase_transform(meta)
        extents = phase_extent(meta)
        for entity, (hx, vy) in PHASE_PLANES.items():
            hx_orbit = "theta" if hx == "theta_phase" else hx
            # 2D views point +y down: the plane's data sit under ``axes``, mirrored relative to the
            # view origin ``entity`` so that the vertical axis (the velocity) points up, and scaled
            # so that the portrait is wider than tall (PHASE_ASPECT), in a box of fixed size.
            (sx, sy), (tx, ty) = transforms[entity]
            rec.log(f"{entity}/axes", rr.Transform3D(translation=[tx, ty, 0.0], scale=[sx, sy, 1.0]),
                    static=True)
            # trail colours are per strip (the mode): a static colour would shadow them
            rec.log(f"{entity}/axes/trail", rr.LineStrips2D.from_fields(radii=rr.Radius.ui_points(1.5)),
                    static=True)
            rec.log(f"{entity}/axes/state", rr.Points2D.from_fields(radii=rr.Radius.ui_points(1.5)),
                    static=True)
            self._log_frame(entity, extents[entity], scales[entity])
            rec.log(f"{entity}/axes/homoclinic_orbit",
                    rr.LineStrips2D([np.column_stack([orbit[hx_orbit], orbit[vy]])],
                                    colors=_ORBIT_COLOR, radii=rr.Radius.ui_points(0.75)), static=True)
        half = meta.track_half_length
        rec.log("cartpole", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("cartpole/track", rr.LineStrips3D([[[-half, 0.0, 0.0], [half, 0.0, 0.0]]],
                                                  colors=0x808080FF, radii=0.008), static=True)
        rec.log("cartpole/track/limits", rr.Boxes3D(
            centers=[[-half, 0.0, 0.0], [half, 0.0, 0.0]], half_sizes=[[0.01, 0.06, 0.08]] * 2,
            colors=0xD62728FF, labels=["-limit", "+limit"]), static=True)
        rec.log("cartpole/cart/body", rr.Boxes3D(half_sizes=[[0.08, 0.05, 0.04]], colors=0x404040FF,
                                                 fill_mode="solid"), static=True)
        rec.log("cartpole/cart/pole/rod", rr.LineStrips3D([[[0.0, 0.0, 0.0], [0.0, 0.0, meta.l]]],
                                                          colors=0x202020FF, radii=0.014), static=True)
        # the pole's tip takes the mode's colour (logged with the animation)
        rec.log("cartpole/cart/pole/tip", rr.Points3D([[0.0, 0.0, meta.l]], radii=0.045), static=True)
        self._log_side_static()

    def _log_side_static(self) -> None:
        """The 2-D side view: ``side/world`` is mirrored (2D views point ``+y`` down), so the
        drawing below it is in physical coordinates, ``x`` along the track, ``y`` up [m]."""
        rec, meta = self.rec, self.meta
        half, l = meta.track_half_length, meta.l
        world = f"{SIDE_ENTITY}/world"
        rec.log(world, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        rec.log(f"{world}/track", rr.LineStrips2D([[[-half, 0.0], [half, 0.0]]], colors=0x808080FF,
                                                  radii=rr.Radius.ui_points(1.5)), static=True)
        ticks = [(x, lab) for x, lab in phase_ticks(-half, half, 7) if abs(abs(x) - half) > 1e-9 * half]
        tick_h = 0.04 * half
        rec.log(f"{world}/track/ticks", rr.LineStrips2D(
            [[[x, 0.0], [x, -tick_h]] for x, _ in ticks], colors=_AXIS_COLOR,
            radii=rr.Radius.ui_points(0.75)), static=True)
        # a label is drawn centred just below its point
        rec.log(f"{world}/track/ticks/labels", rr.Points2D(
            [[x, -tick_h] for x, _ in ticks], labels=[lab for _, lab in ticks], colors=_AXIS_COLOR,
            radii=rr.Radius.ui_points(0.5), show_labels=True), static=True)
        limit_h = 0.06 * half
        rec.log(f"{world}/track/limits", rr.LineStrips2D(
            [[[-half, -limit_h], [-half, limit_h]], [[half, -limit_h], [half, limit_h]]],
            colors=0xD62728FF, radii=rr.Radius.ui_points(2.0)), static=True)
        rec.log(f"{world}/track/limits/labels", rr.Points2D(
            [[-half, -limit_h], [half, -limit_h]], labels=[f"-{half:g} m", f"+{half:g} m"],
            colors=0xD62728FF, radii=rr.Radius.ui_points(0.5), show_labels=True), static=True)
        rec.log(f"{world}/cart/body", rr.Boxes2D(half_sizes=[SIDE_CART_HALF], colors=0x404040FF,
                                                 radii=rr.Radius.ui_points(2.0)), static=True)
        rec.log(f"{world}/cart/pole/rod", rr.LineStrips2D([[[0.0, 0.0], [0.0, l]]], colors=0x202020FF,
                                                          radii=rr.Radius.ui_points(2.5)), static=True)
        # the tip takes the mode's colour (logged with the animation)
        rec.log(f"{world}/cart/pole/tip", rr.Points2D([[0.0, l]], radii=rr.Radius.ui_points(6.0)),
                static=True)

    def _log_series_lines(self, entity: str, column: str) -> None:
        """Style and legend name (with the unit) of a display series."""
        # MinMax: where several rows fall on one pixel the line spans their range
        self.rec.log(entity, rr.SeriesLines(names=series_name(column), colors=_SERIES_COLORS[column],
                                            widths=1.75, aggregation_policy="MinMax"), static=True)

    def _log_frame(self, entity: str, extent: tuple[float, float, float, float], scale: float) -> None:
        """Axes of a phase portrait in its physical units (under ``axes``, so the drawing's velocity
        scale applies to them too): a frame, zero lines, ticks and tick labels on the left and bottom
        edges, and above it the vertical axis' name and the drawing scale."""
        x_lo, x_hi, v_lo, v_hi = extent
        x_ticks = phase_ticks(x_lo, x_hi, 5, angle=entity == "phase/theta")
        v_ticks = phase_ticks(v_lo, v_hi, 5)
        tx = 0.02 * (x_hi - x_lo)  # tick length, horizontal
        tv = 0.03 * (v_hi - v_lo)
        strips = [[[x_lo, v_lo], [x_hi, v_lo], [x_hi, v_hi], [x_lo, v_hi], [x_lo, v_lo]]]
        strips += [[[x, v_lo], [x, v_lo + tv]] for x, _ in x_ticks]
        strips += [[[x_lo, v], [x_lo + tx, v]] for v, _ in v_ticks]
        self.rec.log(f"{entity}/axes/frame", rr.LineStrips2D(strips, colors=_AXIS_COLOR,
                                                             radii=rr.Radius.ui_points(0.5)), static=True)
        zero = []
        if v_lo < 0.0 < v_hi:
            zero.append([[x_lo, 0.0], [x_hi, 0.0]])
        if x_lo < 0.0 < x_hi:
            zero.append([[0.0, v_lo], [0.0, v_hi]])
        if zero:
            self.rec.log(f"{entity}/axes/frame/zero", rr.LineStrips2D(zero, colors=0x8A8A8A60,
                                                                      radii=rr.Radius.ui_points(0.4)),
                         static=True)
        h_title, v_title = PHASE_UNITS[entity]
        h_unit, v_unit = (title.split("[")[1].rstrip("]") for title in (h_title, v_title))
        box_w, box_h = x_hi - x_lo, v_hi - v_lo
        # a label is drawn centred on its point, just below it: a velocity label in the frame's
        # bottom PHASE_LABEL_CLEAR would sit on the row of the horizontal labels (its tick stays)
        v_labelled = [(v, lab) for v, lab in v_ticks if v - v_lo > PHASE_LABEL_CLEAR * box_h]
        pos = [[x, v_lo] for x, _ in x_ticks] + [[x_lo - 0.07 * box_w, v] for v, _ in v_labelled]
        labels = [lab for _, lab in x_ticks] + [lab for _, lab in v_labelled]
        self.rec.log(f"{entity}/axes/frame/ticks", rr.Points2D(
            pos, labels=labels, colors=_AXIS_COLOR, radii=rr.Radius.ui_points(0.5), show_labels=True),
            static=True)
        mid = 0.5 * (x_lo + x_hi)
        # the horizontal axis is named by the view's title and its tick labels; above the frame:
        # the vertical axis and the drawing scale
        self.rec.log(f"{entity}/axes/frame/titles", rr.Points2D(
            [[mid, v_hi + 0.2 * box_h]], labels=[f"{v_title}, drawn 1 {v_unit} : {scale:.2g} {h_unit}"],
            colors=_AXIS_COLOR, radii=rr.Radius.ui_points(0.5), show_labels=True), static=True)

    # -- per block ------------------------------------------------------------------------------
    def __call__(self, block: Mapping[str, np.ndarray]) -> None:
        """Log one block of rows (a ``Recorder`` sink)."""
        cols = self._complete(block)
        t = cols["t"]
        if t.size == 0:
            return
        marks = self._select(t, 1.0 / self.animation_rate, "_next_anim_t")
        self._log_scalars(cols)
        self._log_mode(cols)
        self._log_phase(cols, marks)
        self._log_animation(cols, marks)
        self.rows += int(t.size)

    def _complete(self, block: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return complete_columns(block, self.meta, self.storages)

    def _send_scalar(self, entity: str, t: np.ndarray, values: np.ndarray,
                     index: rr.TimeColumn | None = None) -> None:
        """``values``: (rows,) or (rows, instances); rows with a non-finite entry are skipped.
        ``index``: the time column of ``t`` if already built (reused when no row is skipped)."""
        ok = np.isfinite(values) if values.ndim == 1 else np.all(np.isfinite(values), axis=1)
        if not ok.all():
            t, values, index = t[ok], values[ok], None
        if t.size:
            self.rec.send_columns(entity, indexes=[index or _time(t)],
                                  columns=rr.Scalars.columns(scalars=values))

    def _log_scalars(self, cols: dict[str, np.ndarray]) -> None:
        t = cols["t"]
        index = _time(t)
        for entity, names in SERIES.items():
            if all(n in cols for n in names):
                values = cols[names[0]] if len(names) == 1 else np.column_stack([cols[n] for n in names])
                self._send_scalar(entity, t, values, index)
        active = cols["mode"] == MODE_STABILIZE
        if "Hd" in cols:
            self._send_scalar(HD_ENTITY, t[active], cols["Hd"][active])
        for entity, plot in PLOTS.items():
            for column in plot.columns:
                if column not in cols:
                    continue
                tc, yc = (t[active], cols[column][active]) if column == "Hd" else (t, cols[column])
                rows = envelope(tc, yc, self.display_period)
                if rows.size == 0:
                    continue
                self._send_scalar(f"{entity}/{column}", tc[rows], yc[rows])
        ref = cols["x_c_ref"]
        prev = np.concatenate([[np.nan if self._last_ref is None else self._last_ref], ref[:-1]])
        change = ref != prev
        change[-1] = True  # extend the step line to the end of the block
        self._send_scalar(X_REF_ENTITY, t[change], ref[change])
        self._last_ref = float(ref[-1])
        if self.rows == 0:  # Ebar* is constant: one point at each end of the first block suffices
            self._send_scalar(EBAR_STAR_ENTITY, t[[0, -1]], np.full(2, self.meta.Ebar_star))
        else:
            self._send_scalar(EBAR_STAR_ENTITY, t[-1:], np.full(1, self.meta.Ebar_star))

    def _log_mode(self, cols: dict[str, np.ndarray]) -> None:
        mode = cols["mode"].astype(np.int64)
        t = cols["t"]
        first = self._last_mode is None
        prev = np.concatenate([[-1 if first else self._last_mode], mode[:-1]])
        idx = np.flatnonzero(mode != prev)
        self._last_mode = int(mode[-1])
        if idx.size == 0:
            return
        states = [MODE_NAMES.get(int(m), str(int(m))) for m in mode[idx]]
        self.rec.send_columns(MODE_ENTITY, indexes=[_time(t[idx])],
                              columns=rr.StateChange.columns(state=states))
        texts = []
        for i in idx:
            if first and i == 0:
                texts.append(f"start in {MODE_NAMES.get(int(mode[i]), mode[i])} at t = {t[i]:.3f} s")
                continue
            texts.append(
                f"switch to {MODE_NAMES.get(int(mode[i]), mode[i])} at t = {t[i]:.3f} s: "
                f"theta = {phase_theta(cols['theta'][i], 0.0):+.4f} rad, "
                f"theta_dot = {cols['theta_dot'][i]:+.4f} rad/s, x_c = {cols['x_c'][i]:+.4f} m, "
                f"x_c_dot = {cols['x_c_dot'][i]:+.4f} m/s, Ebar = {cols['Ebar'][i]:+.4f} J/kg")
        self.rec.send_columns(EVENTS_ENTITY, indexes=[_time(t[idx])],
                              columns=rr.TextLog.columns(
                                  text=texts, level=["INFO"] * len(texts),
                                  color=[_MODE_COLORS.get(int(m), 0x808080FF) for m in mode[idx]]))

    def _select(self, t: np.ndarray, period: float, attr: str) -> np.ndarray:
        """Rows on the grid ``k * period``: for each grid time not yet served, the first row at or
        after it (vectorised; the grid is absolute, so blocks continue it seamlessly)."""
        k_next = getattr(self, attr)  # first grid index not yet served
        k_last = math.floor(t[-1] / period + 1e-9)
        if k_last < k_next:
            return np.empty(0, dtype=np.int64)
        grid = np.arange(max(k_next, 0), k_last + 1) * period
        idx = np.unique(np.searchsorted(t, grid - 1e-9 * period, side="left"))
        setattr(self, attr, k_last + 1)
        return idx[idx < t.size]

    def _trail_stride(self, t: np.ndarray) -> int:
        """Rows per drawn trail point: the rows' period rounded up to :attr:`trail_point_period`."""
        if self._stride is None and t.size > 1:
            dt = float(np.median(np.diff(t)))
            self._stride = max(1, round(self.trail_point_period / dt)) if dt > 0 else 1
        return self._stride or 1

    def _log_phase(self, cols: dict[str, np.ndarray], marks: np.ndarray) -> None:
        t = cols["t"]
        ends = self._select(t, self.trail_period, "_next_trail_t")
        if ends.size == 0 or ends[-1] != t.size - 1:
            ends = np.append(ends, t.size - 1)
        mode = cols["mode"].astype(np.int64)
        last_mode = self._last_phase_mode
        joined_mode = mode if last_mode is None else np.concatenate([[last_mode], mode])
        self._last_phase_mode = int(mode[-1])
        # strips also end where the mode changes, so that each strip has one mode (its colour)
        mode_breaks = np.flatnonzero(np.diff(joined_mode) != 0)
        palette = np.array([_MODE_COLORS.get(int(m), 0x808080FF) for m in range(max(_MODE_COLORS) + 1)],
                           dtype=np.uint32)
        for entity, (hx, vy) in PHASE_PLANES.items():
            pts = np.column_stack([cols[hx], cols[vy]])
            last = self._last_point.get(entity)
            # rows of the block with the previous block's last point in front (continuous trail)
            joined = pts if last is None else np.vstack([last, pts])
            off = 0 if last is None else 1
            e = ends + off
            a = np.concatenate([[0], e[:-1]])  # strip j covers rows a[j]..b[j] of `joined`
            b = e.copy()
            seg = np.arange(e.size)
            # (row k, gap): a break between rows k and k + 1; across a wrap of the angle the strip is
            # interrupted (gap 1), at a mode change the next strip starts at row k (gap 0)
            breaks = [(int(k), 0) for k in mode_breaks]
            if hx == "theta_phase":
                breaks += [(int(k), 1) for k in np.flatnonzero(np.abs(np.diff(joined[:, 0])) > math.pi)]
            for k, gap in sorted(breaks):
                j = int(np.searchsorted(b, k, side="right"))
                if j < b.size and a[j] <= k < b[j]:
                    a = np.insert(a, j + 1, k + gap)
                    b = np.insert(b, j, k)
                    seg = np.insert(seg, j, seg[j])
            ok = b > a  # a strip needs two points
            a, b, seg = a[ok], b[ok], seg[ok]
            self._last_point[entity] = (float(pts[-1, 0]), float(pts[-1, 1]))
            if a.size:
                lengths = np.bincount(seg, minlength=e.size)
                # every k-th row of a strip and its last row (its ends join the neighbours)
                k = self._trail_stride(t)
                n_pts = (b - a + k - 1) // k + 1
                offsets = np.concatenate([[0], np.cumsum(n_pts)])
                within = np.arange(offsets[-1]) - np.repeat(offsets[:-1], n_pts)
                index = np.repeat(a, n_pts) + k * within
                index[offsets[1:] - 1] = b
                xy = pa.array(joined[index].astype(np.float32).ravel())
                flat = pa.FixedSizeListArray.from_arrays(xy, 2)
                strips = pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), flat).cast(_STRIPS_TYPE)
                keep = lengths > 0
                colors = palette[np.clip(joined_mode[b], 0, palette.size - 1)]
                self.rec.send_columns(
                    f"{entity}/axes/trail", indexes=[_time(t[ends[keep]])],
                    columns=rr.LineStrips2D.columns(strips=strips, colors=colors).partition(lengths[keep]))
            if marks.size:
                self.rec.send_columns(f"{entity}/axes/state", indexes=[_time(t[marks])],
                                      columns=rr.Points2D.columns(
                                          positions=pts[marks],
                                          colors=palette[np.clip(mode[marks], 0, palette.size - 1)]))

    def _log_animation(self, cols: dict[str, np.ndarray], idx: np.ndarray) -> None:
        t = cols["t"]
        if idx.size == 0:
            return
        x_c = cols["x_c"][idx]
        half = 0.5 * cols["theta"][idx]
        quat = np.column_stack([np.zeros_like(half), np.sin(half), np.zeros_like(half), np.cos(half)])
        time = [_time(t[idx])]
        trans = np.column_stack([x_c, np.zeros_like(x_c), np.zeros_like(x_c)])
        self.rec.send_columns("cartpole/cart", indexes=time,
                              columns=rr.Transform3D.columns(translation=trans))
        self.rec.send_columns("cartpole/cart/pole", indexes=time,
                              columns=rr.Transform3D.columns(quaternion=quat))
        mode = np.clip(cols["mode"][idx].astype(np.int64), 0, max(_MODE_COLORS))
        tip = np.array([_MODE_COLORS.get(int(m), 0x808080FF) for m in mode], dtype=np.uint32)
        self.rec.send_columns("cartpole/cart/pole/tip", indexes=time,
                              columns=rr.Points3D.columns(colors=tip))
        # the side view (y up under side/world): rotation about +z by -theta takes the tip (0, l)
        # to l (sin theta, cos theta), as in 3-D (EQUATIONS 1)
        world = f"{SIDE_ENTITY}/world"
        quat_z = np.column_stack([np.zeros_like(half), np.zeros_like(half), -np.sin(half), np.cos(half)])
        self.rec.send_columns(f"{world}/cart", indexes=time,
                              columns=rr.Transform3D.columns(translation=trans))
        self.rec.send_columns(f"{world}/cart/pole", indexes=time,
                              columns=rr.Transform3D.columns(quaternion=quat_z))
        self.rec.send_columns(f"{world}/cart/pole/tip", indexes=time,
                              columns=rr.Points2D.columns(colors=tip))


def log_trajectory(traj: Trajectory, path: str | Path | None = None, *,
                   rec: rr.RecordingStream | None = None, meta: LogMeta | None = None,
                   title: str | None = None, spawn: bool = False) -> rr.RecordingStream:
    """Log a finished trajectory column-wise (one ``send_columns`` per entity).

    Parameters
    ----------
    traj : Trajectory
        Columns ``RECORDED`` (+ ``DERIVED`` when present) and metadata.
    path : str or Path, optional
        ``.rrd`` file to write; the file is complete when this function returns.
    rec : rerun.RecordingStream, optional
        Log into this stream instead of opening one (``path``/``spawn`` are then ignored).
    meta : LogMeta, optional
        Defaults to :meth:`LogMeta.from_trajectory` of ``traj.meta``.
    title : str, optional
        Recording name.
    spawn : bool
        Also stream to a new viewer.
    """
    from cartpole_mj.viz.blueprint import default_blueprint

    meta = meta or LogMeta.from_trajectory(traj.meta, title)
    own = rec is None
    # the default blueprint with value axes fitted to the data (labelled ticks at every size)
    cols = complete_columns(traj.columns, meta)
    fitted = default_blueprint(plot_ranges(cols, meta), meta)
    if rec is None:
        rec = open_recording(path, spawn=spawn, title=meta.title, blueprint=fitted)
    elif rec in _DEFAULT_LAYOUT:
        rec.send_blueprint(fitted, make_active=True, make_default=True)
    logger = RerunLogger(rec, meta)
    logger(cols)
    if own:
        rec.flush()
        if path is not None and not spawn:
            rec.disconnect()
    return rec
