"""rerun logging: read the .rrd back with rerun's own reader (rerun.chunk.RrdReader)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme, simulate
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import Recorder, Trajectory
from cartpole_mj.viz.meta import LogMeta, homoclinic_orbit, phase_theta
from cartpole_mj.viz.rerun_log import (
    EVENTS_ENTITY,
    MODE_ENTITY,
    PHASE_ASPECT,
    PHASE_PLANES,
    SERIES,
    SERIES_NAMES,
    X_REF_ENTITY,
    RerunLogger,
    log_trajectory,
    open_recording,
    phase_velocity_scale,
)
from cartpole_mj.viz.rrd_read import read_recording as read_rrd


@pytest.fixture(scope="module")
def logged(switching_run, tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    log_trajectory(switching_run.trajectory, path)
    return switching_run, read_rrd(path)


def _ns(t: float) -> int:
    return round(t * 1e9)


def test_expected_entities_present(logged):
    _, ent = logged
    expected = {f"/{e}" for e in SERIES} | {f"/{X_REF_ENTITY}"} | {
        "/storage/Hd", "/reference/Ebar_star", f"/{MODE_ENTITY}", f"/{EVENTS_ENTITY}",
        "/cartpole/cart", "/cartpole/cart/pole", "/cartpole/track", "/cartpole/track/limits",
        "/side/world", "/side/world/track", "/side/world/track/limits", "/side/world/track/ticks/labels",
        "/side/world/cart", "/side/world/cart/body", "/side/world/cart/pole", "/side/world/cart/pole/rod",
        "/side/world/cart/pole/tip"}
    for plane in PHASE_PLANES:
        expected |= {f"/{plane}/axes", f"/{plane}/axes/homoclinic_orbit", f"/{plane}/axes/trail",
                     f"/{plane}/axes/state"}
    assert expected <= set(ent), sorted(expected - set(ent))


def test_scalar_row_counts_and_values(logged):
    run, ent = logged
    traj = run.trajectory
    n = len(traj)
    state = ent["/state"]
    assert len(state["time"]) == n
    values = np.asarray(state["Scalars:scalars"])
    assert values.shape == (n, 4)
    for i, name in enumerate(SERIES["state"]):
        np.testing.assert_array_equal(values[:, i], traj[name])
    assert ent["/state"]["static"]["SeriesLines:names"] == [SERIES_NAMES["state"]]
    assert SERIES_NAMES["state"] == ["theta [rad]", "theta_dot [rad/s]", "x_c [m]", "x_c_dot [m/s]"]
    np.testing.assert_array_equal(state["time"], np.round(traj["t"] * 1e9).astype(np.int64))
    # the last row carries no command (NaN) and is not logged
    inputs = np.asarray(ent["/input"]["Scalars:scalars"])
    assert inputs.shape == (n - 1, 3) == (np.count_nonzero(np.isfinite(traj["v_bar"])), 3)
    np.testing.assert_array_equal(inputs[:, 1], traj["v_bar"][:-1])
    # x_c* = 0 throughout: logged at the start and the end only
    assert len(ent[f"/{X_REF_ENTITY}"]["time"]) == 2
    # Hd only while the stabiliser is active
    active = traj["mode"] == MODE_STABILIZE
    assert len(ent["/storage/Hd"]["time"]) == np.count_nonzero(active) > 0
    np.testing.assert_allclose(np.ravel(ent["/storage/Hd"]["Scalars:scalars"]), traj["Hd"][active])
    ebar_err = np.asarray(ent["/energy"]["Scalars:scalars"])[:, 2]
    meta = LogMeta.from_trajectory(traj.meta)
    np.testing.assert_allclose(ebar_err, traj["Ebar"] - meta.Ebar_star, atol=1e-12)


def test_mode_lane_switches_at_switch_time(logged):
    run, ent = logged
    st = run.metrics["switch_time"]
    lane = ent[f"/{MODE_ENTITY}"]
    states = [s[0] for s in lane["StateChange:state"]]
    assert states[:2] == ["swing-up", "stabilize"]
    assert lane["time"][0] == 0
    assert lane["time"][1] == _ns(st)
    assert len(states) == 1 + run.metrics["n_switches_to_stabilizer"] + run.metrics["n_switches_to_swingup"]
    config = lane["static"]["StateConfiguration:values"]
    assert config == [["swing-up", "stabilize"]]
    events = ent[f"/{EVENTS_ENTITY}"]
    assert events["time"][1] == _ns(st)
    text = events["TextLog:text"][1][0]
    assert f"t = {st:.3f} s" in text and "switch to stabilize" in text
    k = int(np.flatnonzero(run.trajectory["t"] == st)[0])  # the state at that instant is in the text
    assert f"theta = {run.trajectory['theta_wrapped'][k]:+.4f} rad" in text
    assert f"x_c = {run.trajectory['x_c'][k]:+.4f} m" in text


def test_phase_portraits_and_animation(logged):
    run, ent = logged
    traj = run.trajectory
    meta = LogMeta.from_trajectory(traj.meta)
    orbit = homoclinic_orbit(meta)
    scales = phase_velocity_scale(meta)
    for plane in PHASE_PLANES:
        # velocity axis up (the plane is mirrored in y under the view origin) and scaled so that the
        # drawn homoclinic orbit is PHASE_ASPECT times wider than tall
        (sx, sy, sz), = ent[f"/{plane}/axes"]["static"]["Transform3D:scale"][0]
        (tx, ty, _), = ent[f"/{plane}/axes"]["static"]["Transform3D:translation"][0]
        assert sz == 1.0 and sy < 0 < sx and -sy / sx == pytest.approx(scales[plane], rel=1e-6)
        orbit_pts = np.asarray(ent[f"/{plane}/axes/homoclinic_orbit"]["static"]["LineStrips2D:strips"][0][0])
        drawn = orbit_pts * [sx, sy] + [tx, ty]
        # the drawing maps the orbit's box onto [-1/2, 1/2] x [-h/2, h/2], h = 1 / PHASE_ASPECT
        assert np.ptp(drawn[:, 0]) == pytest.approx(1.0, rel=1e-5)
        assert np.ptp(drawn[:, 0]) / np.ptp(drawn[:, 1]) == pytest.approx(PHASE_ASPECT[plane], rel=1e-5)
        assert np.abs(drawn.min(axis=0) + drawn.max(axis=0)).max() < 1e-5  # centred
        assert 1.0 <= PHASE_ASPECT[plane] <= 3.0  # the raw planes are 3 to 9 times taller than wide
    strip = np.asarray(ent["/phase/theta/axes/homoclinic_orbit"]["static"]["LineStrips2D:strips"][0][0])
    np.testing.assert_allclose(strip[:, 1], orbit["theta_dot"], rtol=1e-6)  # stored as float32
    # the last trail strip ends at the final state
    last = np.asarray(ent["/phase/theta/axes/trail"]["LineStrips2D:strips"][-1][-1][-1])
    want = (phase_theta(traj["theta"][-1], meta.phase_center), traj["theta_dot"][-1])
    np.testing.assert_allclose(last, want, rtol=1e-5)
    # animation decimated to ~60 Hz, cart translation = x_c at those instants
    cart = ent["/cartpole/cart"]
    duration = traj["t"][-1]
    assert 0.9 * 60 * duration <= len(cart["time"]) <= 60 * duration + 2
    t_anim = cart["time"] / 1e9
    idx = np.searchsorted(traj["t"], t_anim - 1e-9)
    trans = np.asarray([row[0] for row in cart["Transform3D:translation"]])
    np.testing.assert_allclose(trans[:, 0], traj["x_c"][idx], atol=1e-6)
    quat = np.asarray([row[0] for row in ent["/cartpole/cart/pole"]["Transform3D:quaternion"]])
    # rotation about +y by theta: the tip (0, 0, l) goes to l (sin theta, 0, cos theta) (EQUATIONS 1)
    qs, qc = quat[:, 1], quat[:, 3]
    np.testing.assert_allclose(2 * qs * qc, np.sin(traj["theta"][idx]), atol=1e-5)
    np.testing.assert_allclose(qc**2 - qs**2, np.cos(traj["theta"][idx]), atol=1e-5)


def test_streaming_sink_logs_the_same_rows(switching_run, tmp_path):
    """Recorder(sink=RerunLogger) with small blocks and keep=False: same rows, bounded memory."""
    config = RunConfig(duration=round(switching_run.metrics["switch_time"] + 1.0, 3))
    plant = make_plant(config)
    scheme = make_scheme(config, plant)
    meta = LogMeta.from_trajectory({"config": config.to_dict()})
    path = tmp_path / "live.rrd"
    rec = open_recording(path)
    logger = RerunLogger(rec, meta, storages=scheme.storages)
    recorder = Recorder(chunk=977, sink=logger, keep=False)
    run_loop(plant, scheme, config.x0, config.duration, config.x_ref, recorder)
    recorder.flush()
    rec.flush()
    rec.disconnect()
    assert recorder.columns()["t"].size == 0  # nothing kept in memory
    ent = read_rrd(path)
    n = round(config.duration / config.control_period) + 1
    assert n > 977 * 5  # several blocks
    assert logger.rows == n
    assert len(ent["/state"]["time"]) == n
    assert len(ent["/storage/U"]["time"]) == n
    reference = simulate(config)
    st = reference.metrics["switch_time"]
    assert st is not None
    lane = ent[f"/{MODE_ENTITY}"]
    assert [s[0] for s in lane["StateChange:state"]][:2] == ["swing-up", "stabilize"]
    assert lane["time"][1] == _ns(st)
    hd_rows = np.count_nonzero(reference.trajectory["mode"] == MODE_STABILIZE)
    assert len(ent["/storage/Hd"]["time"]) == hd_rows
    np.testing.assert_allclose(np.ravel(ent["/storage/U"]["Scalars:scalars"]), reference.trajectory["U"],
                               rtol=1e-12, atol=1e-12)
    # the trail is continuous across blocks: consecutive strips share their joint point
    trail = ent["/phase/x_p/axes/trail"]["LineStrips2D:strips"]
    for a, b in itertools.pairwise(trail):
        np.testing.assert_allclose(a[-1][-1], b[0][0])


def test_meta_defaults_for_partial_rig_metadata():
    meta = LogMeta.from_trajectory({"title": "rig run"})
    assert meta.title == "rig run" and meta.l > 0 and meta.phase_center == math.pi
    traj = Trajectory({"t": np.array([0.0, 0.01]), "theta": np.array([0.1, 0.1]),
                       "x_c": np.zeros(2), "theta_dot": np.zeros(2), "x_c_dot": np.zeros(2),
                       "v": np.array([0.0, np.nan]), "v_bar": np.array([0.0, np.nan]),
                       "force": np.array([0.0, np.nan]), "mode": np.array([1.0, 1.0]),
                       "status": np.zeros(2), "x_c_ref": np.zeros(2)}, {"title": "rig run"})
    assert RerunLogger  # logging works without U/Hd columns or a scheme
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "rig.rrd"
        log_trajectory(traj, path)
        ent = read_rrd(path)
    assert len(ent["/state"]["time"]) == 2
    assert "/storage/Hd" not in ent or "time" not in ent["/storage/Hd"]
    assert [s[0] for s in ent[f"/{MODE_ENTITY}"]["StateChange:state"]] == ["stabilize"]


def test_default_blueprint_is_in_the_file(logged, tmp_path):
    from collections import Counter

    from rerun.chunk import RrdReader

    run, _ = logged
    path = tmp_path / "bp.rrd"
    log_trajectory(run.trajectory, path)
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    kinds: Counter[str] = Counter()
    origins = set()
    for chunk in reader.stream(store=bp).collect().stream():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            kinds.update(v[0] for v in batch.column("ViewBlueprint:class_identifier").to_pylist())
            origins.update(v[0] for v in batch.column("ViewBlueprint:space_origin").to_pylist())
    # the cart-pole is a 2-D side view (``/side``); the 3-D entities stay in the file, not in the layout
    assert kinds == Counter({"TimeSeries": 9, "2D": 4, "StateTimeline": 1, "TextLog": 1}), kinds
    assert {"/phase/theta", "/phase/x_p", "/phase/y_p", "/side", "/mode", "/events"} <= origins


def test_side_view_follows_the_cart_and_the_pole(logged):
    """The 2-D side view: ``side/world`` mirrors y (2D views point y down); below it the cart is at
    ``x_c`` and the pole's tip at ``x_c + l sin theta``, height ``l cos theta`` (EQUATIONS 1), in the
    mode's colour; the track's limits and tick labels are at the run's track."""
    from cartpole_mj.viz.rerun_log import _MODE_COLORS

    run, ent = logged
    traj = run.trajectory
    meta = LogMeta.from_trajectory(traj.meta)
    world = ent["/side/world"]["static"]
    np.testing.assert_allclose(world["Transform3D:scale"][0][0], [1.0, -1.0, 1.0])
    cart = ent["/side/world/cart"]
    t_anim = cart["time"] / 1e9
    assert 0.9 * 60 * traj["t"][-1] <= len(t_anim)
    idx = np.searchsorted(traj["t"], t_anim - 1e-9)
    x_c = np.asarray([row[0] for row in cart["Transform3D:translation"]])[:, 0]
    np.testing.assert_allclose(x_c, traj["x_c"][idx], atol=1e-6)
    pole = ent["/side/world/cart/pole"]
    np.testing.assert_array_equal(pole["time"], cart["time"])
    (rod,) = ent["/side/world/cart/pole/rod"]["static"]["LineStrips2D:strips"][0]
    np.testing.assert_allclose(rod, [[0.0, 0.0], [0.0, meta.l]], rtol=1e-6)
    # rotate the rod's end (0, l) by each quaternion (about +z): x = -2 qz qw l, y = (qw^2 - qz^2) l
    quat = np.asarray([row[0] for row in pole["Transform3D:quaternion"]])
    assert np.allclose(quat[:, :2], 0.0)
    qz, qw = quat[:, 2], quat[:, 3]
    theta = traj["theta"][idx]
    np.testing.assert_allclose(-2 * qz * qw * meta.l, meta.l * np.sin(theta), atol=1e-5)
    np.testing.assert_allclose((qw**2 - qz**2) * meta.l, meta.l * np.cos(theta), atol=1e-5)
    colors = np.ravel(ent["/side/world/cart/pole/tip"]["Points2D:colors"]).astype(np.uint32)
    want = [_MODE_COLORS[int(m)] for m in traj["mode"][idx]]
    np.testing.assert_array_equal(colors, want)
    half = meta.track_half_length
    limits = ent["/side/world/track/limits/labels"]["static"]
    assert limits["Points2D:labels"][0] == [f"-{half:g} m", f"+{half:g} m"]
    ticks = [float(x) for x in ent["/side/world/track/ticks/labels"]["static"]["Points2D:labels"][0]]
    assert 0.0 in ticks and all(-half < x < half for x in ticks) and len(ticks) >= 3


def test_trails_and_markers_take_the_mode_colour(logged):
    """Each trail strip lies in one mode and has its colour: swing-up orange, stabiliser blue."""
    from cartpole_mj.viz.rerun_log import _MODE_COLORS

    run, ent = logged
    traj = run.trajectory
    st = run.metrics["switch_time"]
    for plane in PHASE_PLANES:
        trail = ent[f"/{plane}/axes/trail"]
        times = np.asarray(trail["time"]) / 1e9
        colors = trail["LineStrips2D:colors"]
        for t_end, strip_colors in zip(times, colors, strict=True):
            want = _MODE_COLORS[0] if t_end < st - 1e-9 else _MODE_COLORS[1]
            # a block ending right at the switch holds the last swing-up strip and the first
            # stabiliser strip (one point)
            assert want in strip_colors or abs(t_end - st) < 0.11, (plane, t_end)
        assert {c for row in colors for c in row} == set(_MODE_COLORS.values())
        marks = ent[f"/{plane}/axes/state"]
        t_marks = np.asarray(marks["time"]) / 1e9
        mark_colors = np.array([row[0] for row in marks["Points2D:colors"]])
        np.testing.assert_array_equal(mark_colors == _MODE_COLORS[1], t_marks >= st - 1e-9)
    assert len(traj) > 0
