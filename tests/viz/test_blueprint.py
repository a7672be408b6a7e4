"""The default blueprint and its display entities: one unit per panel, units in every title and
series name, labelled value axes, phase-portrait axes, the display envelope (no browser)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rerun.blueprint as rrb

from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.viz.blueprint import (
    CARTPOLE_VIEW,
    LABEL_PX,
    PLOT_PX,
    axis_range,
    default_blueprint,
    panel_contents,
)
from cartpole_mj.viz.meta import LogMeta
from cartpole_mj.viz.rerun_log import (
    DISPLAY_PERIOD,
    FULL_RATE_ENTITIES,
    PHASE_LABEL_CLEAR,
    PHASE_PLANES,
    PHASE_UNITS,
    PLOTS,
    SIDE_CART_HALF,
    SIDE_ENTITY,
    UNITS,
    envelope,
    log_trajectory,
    phase_extent,
    phase_ticks,
    phase_velocity_scale,
    plot_ranges,
    side_view_bounds,
)
from cartpole_mj.viz.rrd_read import read_recording


@pytest.fixture(scope="module")
def logged(switching_run, tmp_path_factory):
    path = tmp_path_factory.mktemp("bp") / "run.rrd"
    log_trajectory(switching_run.trajectory, path)
    return switching_run, read_recording(path), path


def _views(node) -> list:
    if isinstance(node, rrb.View):
        return [node]
    return [v for item in node.contents for v in _views(item)]


def _unit(name: str) -> str:
    return name[name.rindex("[") + 1:name.rindex("]")]


def _series_names(ent: dict, contents: list[str]) -> dict[str, str]:
    """entity -> series name of every entity with SeriesLines a panel's contents select."""
    out = {}
    for expr in contents:
        prefix = expr.removesuffix("/**")
        for path, entry in ent.items():
            names = entry["static"].get("SeriesLines:names")
            if names and (path == prefix or (expr.endswith("/**") and path.startswith(prefix + "/"))):
                out[path] = names[0][0]
    return out


def test_one_unit_per_panel_units_in_every_title_and_series_name(logged):
    _, ent, _ = logged
    views = _views(default_blueprint().root_container)
    series_views = [v for v in views if v.class_identifier == "TimeSeries"]
    assert len(series_views) == len(PLOTS) == 9
    units_seen = set()
    for entity, plot in PLOTS.items():
        assert [str(v.origin) for v in series_views if str(v.name) == plot.title] == [f"/{entity}"]
        assert f"[{plot.unit}]" in plot.title
        names = _series_names(ent, panel_contents(entity))
        assert len(names) == len(plot.columns) + len(plot.references), (entity, names)
        assert {_unit(n) for n in names.values()} == {plot.unit}, (entity, names)  # one unit per panel
        units_seen.add(plot.unit)
        for path in names:
            assert "time" in ent[path], f"{path} has no rows"
    # angles, rates, positions, speeds, energies, accelerations and forces each have their own panel
    assert {"rad", "rad/s", "m", "m/s", "J/kg", "m/s^2", "N"} <= units_seen
    assert {UNITS[c] for p in PLOTS.values() for c in p.columns} == units_seen
    # U and Hd are on separate scales (Hd is not flattened by U)
    assert [p.columns for e, p in PLOTS.items() if "U" in p.columns] == [("U",)]
    assert [p.columns for e, p in PLOTS.items() if "Hd" in p.columns] == [("Hd",)]
    # the full-rate entities are not drawn, but carry units in their series names too
    for e in FULL_RATE_ENTITIES:
        assert all("[" in n for n in ent[f"/{e}"]["static"]["SeriesLines:names"][0])


def test_phase_views_name_their_horizontal_axis_with_units_and_have_fixed_bounds():
    # the vertical axis is named inside the view, above its frame (the titles entity, checked in
    # test_phase_axes_ticks_labels_and_scale_are_logged): a half-width tile's name must stay short
    all_views = _views(default_blueprint().root_container)
    views = {str(v.origin): v for v in all_views if v.class_identifier == "2D"}
    assert set(views) == {f"/{p}" for p in PHASE_PLANES} | {f"/{SIDE_ENTITY}"}
    for plane, (h, _) in PHASE_UNITS.items():
        assert str(views[f"/{plane}"].name).startswith(f"{h}: ")
        assert len(str(views[f"/{plane}"].name)) <= 24 or plane == "phase/theta"


def _bounds(view) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(x_range, y_range)`` of a Spatial2DView's VisualBounds2D."""
    (vb,) = [p for p in view.properties.values() if isinstance(p, rrb.VisualBounds2D)]
    (r,) = vb.range.as_arrow_array().to_pylist()
    return tuple(r["x_range"]), tuple(r["y_range"])


@pytest.mark.parametrize("half, l", [(1.5, 0.484), (1.0, 0.484), (0.4, 1.2), (3.0, 0.15), (10.0, 0.5)])
def test_cartpole_view_is_2d_and_fitted_to_the_track_and_the_pendulum(half, l):
    """The cart-pole view is a 2-D side view (the web viewer honours its bounds; it ignored a 3-D
    camera): its bounds hold the track and the pole's reach [-l, l] (hanging to upright, y up ->
    view y down), and are not much larger, so the pendulum fills the tile's height."""
    meta = LogMeta(l=l, track_half_length=half)
    views = [v for v in _views(default_blueprint(meta=meta).root_container) if str(v.name) == CARTPOLE_VIEW]
    assert [(v.class_identifier, str(v.origin)) for v in views] == [("2D", f"/{SIDE_ENTITY}")]
    assert not [v for v in _views(default_blueprint().root_container) if v.class_identifier == "3D"]
    (x0, x1), (y0, y1) = _bounds(views[0])
    np.testing.assert_allclose([x0, x1, y0, y1], np.ravel(side_view_bounds(meta)), rtol=1e-6)
    assert x0 < -half - SIDE_CART_HALF[0] and half + SIDE_CART_HALF[0] < x1  # the cart at either stop
    assert y0 < -l and l < y1  # upright tip (view y = -l) and hanging tip (+l)
    assert x1 - x0 <= 1.2 * 2 * half + 0.2
    # not much taller than the pole's reach: except for the tick labels under a long track
    assert y1 - y0 <= max(1.2 * 2 * l, l + 0.25 * half)
    # a pendulum that is long against the track is drawn with its full height
    if l > half:
        assert y1 - y0 <= 1.2 * 2 * l


def test_cartpole_view_in_the_file_is_fitted_to_the_run(logged):
    """``log_trajectory`` writes the blueprint fitted to the run's track (not the defaults')."""
    from rerun.chunk import RrdReader

    run, _, path = logged
    meta = LogMeta.from_trajectory(run.trajectory.meta)
    (bp,) = RrdReader(path).blueprints()
    found = []
    for chunk in RrdReader(path).stream(store=bp).collect().stream():
        batch = chunk.to_record_batch()
        if "VisualBounds2D:range" in batch.schema.names:
            found += [(tuple(r["x_range"]), tuple(r["y_range"]))
                      for rows in batch.column("VisualBounds2D:range").to_pylist() for r in rows]
    assert meta.track_half_length != LogMeta().track_half_length  # the test run's track is not the default
    assert found.count(side_view_bounds(meta)) == 1, found
    assert side_view_bounds(LogMeta()) not in found


def test_phase_axes_ticks_labels_and_scale_are_logged(logged):
    run, ent, _ = logged
    meta = LogMeta.from_trajectory(run.trajectory.meta)
    scales = phase_velocity_scale(meta)
    for plane, (h, v) in PHASE_UNITS.items():
        labels = ent[f"/{plane}/axes/frame/ticks"]["static"]["Points2D:labels"][0]
        assert len(labels) >= 5 and "0" in labels
        titles = ent[f"/{plane}/axes/frame/titles"]["static"]["Points2D:labels"][0]
        assert titles[0].startswith(v)
        assert f"{scales[plane]:.2g} {h.split('[')[1].rstrip(']')}" in titles[0]  # the drawing scale
        assert "/" + plane + "/axes/frame" in ent
        # no velocity label on the row of the horizontal labels (the frame's bottom edge)
        x_lo, _, v_lo, v_hi = phase_extent(meta)[plane]
        pos = ent[f"/{plane}/axes/frame/ticks"]["static"]["Points2D:positions"][0]
        v_at = [i for i, p in enumerate(pos) if p[0] < x_lo - 1e-9]
        v_rows = [pos[i][1] for i in v_at]
        assert min(v_rows) - v_lo > PHASE_LABEL_CLEAR * (v_hi - v_lo)
        v_numbers = [float(labels[i]) for i in v_at]
        assert 0.0 in v_numbers and max(v_numbers) > 0  # at least zero and one positive rate labelled
    theta_labels = ent["/phase/theta/axes/frame/ticks"]["static"]["Points2D:labels"][0]
    assert theta_labels[:5] == ["0", "pi/2", "pi", "3pi/2", "2pi"]  # the window (0, 2 pi] of a swing-up


def test_phase_ticks():
    labels = [lab for _, lab in phase_ticks(-math.pi, math.pi, angle=True)]
    assert labels == ["-pi", "-pi/2", "0", "pi/2", "pi"]
    ticks = phase_ticks(-9.3, 9.3)
    assert [lab for _, lab in ticks] == ["-5", "0", "5"]
    assert [lab for _, lab in phase_ticks(-0.62, 0.62)] == ["-0.5", "0", "0.5"]
    for lo, hi in [(-0.31, 1.7), (-123.0, 40.0), (0.02, 0.09)]:
        pos = [p for p, _ in phase_ticks(lo, hi)]
        assert 2 <= len(pos) <= 6 and lo <= min(pos) and max(pos) <= hi


def test_envelope_keeps_peaks_and_ends():
    t = np.arange(0.0, 3.0, 0.001)
    y = np.sin(7 * t) + (t > 1.2345) * 0.8
    y[1700] = 5.0  # a one-row spike
    y[10] = np.nan
    rows = envelope(t, y, 0.02)
    assert rows[0] == 0 and rows[-1] == t.size - 1 and 10 not in rows
    assert np.all(np.diff(rows) > 0)
    assert rows.size <= 2 * 150 + 2 and rows.size < t.size / 9
    assert 1700 in rows  # the spike survives
    buckets = np.floor(t / 0.02 + 1e-9).astype(int)
    for b in (0, 61, 149):
        inside = np.flatnonzero((buckets == b) & np.isfinite(y))
        kept = rows[buckets[rows] == b]
        assert y[kept].max() == np.nanmax(y[inside]) and y[kept].min() == np.nanmin(y[inside])


def test_display_entities_hold_the_envelope_of_the_full_data(logged):
    from cartpole_mj.viz.rerun_log import complete_columns

    run, ent, _ = logged
    traj = complete_columns(run.trajectory.columns, LogMeta.from_trajectory(run.trajectory.meta))
    n = len(run.trajectory)
    for entity, plot in PLOTS.items():
        for column in plot.columns:
            disp = ent[f"/{entity}/{column}"]
            t = disp["time"] / 1e9
            values = np.ravel(disp["Scalars:scalars"])
            full = traj[column]
            if column == "Hd":
                full = np.where(traj["mode"] == MODE_STABILIZE, full, np.nan)
            assert len(t) < n / 4 and len(t) <= 2 * traj["t"][-1] / DISPLAY_PERIOD + 4, (entity, len(t))
            k = np.rint(t * 1000).astype(int)  # 1 kHz rows
            np.testing.assert_array_equal(values, full[k])
            assert values.max() == np.nanmax(full[np.isfinite(full)])
            assert values.min() == np.nanmin(full[np.isfinite(full)])


def test_axis_range_labels_two_ticks_and_keeps_the_data():
    assert axis_range(-1.44, 1.58) is None  # rerun's own axis labels -1, 0, 1
    assert axis_range(-22.3, 17.5) is None
    lo, hi = axis_range(0.9, 6.3)
    assert lo < 0.0 and 10.0 < hi < 11.0  # labelled 0 and 10
    cases = [(0.9, 6.3), (-0.23, 0.51), (4.2, 77.0), (-6.6, 7.3), (0.0, 0.0), (2e-3, 9e-3), (-310.0, -120.0)]
    for a, b in cases:
        fitted = axis_range(a, b)
        lo, hi = fitted if fitted is not None else (a - 0.05 * (b - a), b + 0.05 * (b - a))
        assert lo <= a and b <= hi
        # some power-of-ten step has two multiples strictly inside, far enough apart to be labelled
        ok = False
        for k in range(-6, 6):
            s = 10.0 ** k
            inside = math.floor(hi / s - 1e-9) - math.ceil(lo / s + 1e-9) + 1
            ok |= inside >= 2 and PLOT_PX * s / ((hi - lo) * (1.1 if fitted is None else 1.0)) >= LABEL_PX
        assert ok or a == b, (a, b, fitted)


def test_fitted_blueprint_is_in_the_file(logged):
    from rerun.chunk import RrdReader

    run, _, path = logged
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    ranges = []
    for chunk in reader.stream(store=bp).collect().stream():
        batch = chunk.to_record_batch()
        if "ScalarAxis:range" in batch.schema.names:
            ranges += [r for r in batch.column("ScalarAxis:range").to_pylist() if r]
    want = [axis_range(*r) for r in plot_ranges_of(run).values()]
    assert len(ranges) == sum(w is not None for w in want) >= 1


def plot_ranges_of(run) -> dict[str, tuple[float, float]]:
    from cartpole_mj.viz.rerun_log import complete_columns

    meta = LogMeta.from_trajectory(run.trajectory.meta)
    return plot_ranges(complete_columns(run.trajectory.columns, meta), meta)


def _axis_ranges(path) -> list:
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    out = []
    for bp in reader.blueprints():
        for chunk in reader.stream(store=bp).collect().stream():
            batch = chunk.to_record_batch()
            if "ScalarAxis:range" in batch.schema.names:
                out += [r for r in batch.column("ScalarAxis:range").to_pylist() if r]
    return out


def test_a_stream_opened_with_the_default_layout_gets_the_fitted_one(switching_run, tmp_path):
    """The rig opens its recording itself and then logs the trajectory into it: the default layout
    is replaced by the fitted one; a stream opened with another blueprint keeps it."""
    from cartpole_mj.viz.rerun_log import open_recording

    rec = open_recording(tmp_path / "rig.rrd", title="rig")
    log_trajectory(switching_run.trajectory, rec=rec)
    rec.flush()
    rec.disconnect()
    assert len(_axis_ranges(tmp_path / "rig.rrd")) >= 1
    own = rrb.Blueprint(rrb.TimeSeriesView(origin="/state"))
    rec = open_recording(tmp_path / "own.rrd", title="own", blueprint=own)
    log_trajectory(switching_run.trajectory, rec=rec)
    rec.flush()
    rec.disconnect()
    assert _axis_ranges(tmp_path / "own.rrd") == []


def test_pole_pixels_measures_the_tip_above_the_track():
    """``experiments/viewer_screenshots.py``'s measurement of the drawn pole (docs/guide/viewer.md):
    on a synthetic screenshot, the tip's blue disc 70 px above a grey track line in the cart-pole
    view reads 70 px; no tip (or no view) reads None."""
    from experiments.viewer_screenshots import pole_pixels
    from tests.viz.chromium import view_rects

    bp = default_blueprint()
    image = np.full((900, 1440, 3), 255, np.uint8)
    (x0, y0, x1, y1), = [r for k, r in view_rects(bp, (1440, 900)).items() if k == CARTPOLE_VIEW]
    track = (y0 + y1) // 2 + 20
    image[track - 1:track + 2, x0 + 60:x1 - 60] = 0x80
    image[track - 70 - 5:track - 70 + 6, (x0 + x1) // 2 - 5:(x0 + x1) // 2 + 6] = (0x3D, 0x8B, 0xE8)
    assert pole_pixels(image, bp) == 70
    image[:] = 255
    image[track - 1:track + 2, x0 + 60:x1 - 60] = 0x80
    assert pole_pixels(image, bp) is None
