"""End-stop contact is an event (issue 21, item 5): counted in the metrics of every engine, reported by
``run`` and sweeps (a run that touched the stop is not a success), and the SNF plant stops the cart at
the track it is given."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.cli import main
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.plant.snf import SNFPlant
from cartpole_mj.simulation.metrics import MetricsAccumulator, run_metrics
from cartpole_mj.simulation.trajectory import RECORDED, Trajectory

TS = 0.01


def _columns(x_c: np.ndarray) -> dict[str, np.ndarray]:
    """A run ending stabilised at the origin whose cart follows ``x_c`` before its final 2 s."""
    n = x_c.size + 200
    cols = {name: np.zeros(n) for name in RECORDED}
    cols["t"] = np.arange(n) * TS
    cols["x_c"][: x_c.size] = x_c
    cols["mode"][:] = MODE_STABILIZE
    cols["theta_wrapped"] = np.zeros(n)
    return cols


@pytest.mark.parametrize("track", [0.2, 1.0, 3.5])
def test_contacts_and_time_at_the_stop_are_counted_exactly(track: float) -> None:
    # inside, at the stop exactly (3 rows), inside, beyond it (2 rows), inside, the other stop (1 row)
    x = np.array([0.0, 0.5, 1.0, 1.0, 1.0, 0.9, 1.02, 1.05, 0.99, -0.5, -1.0, -0.2]) * track
    m = run_metrics(Trajectory(_columns(x)), track, TS)
    assert m["end_stop_contacts"] == 3
    assert m["end_stop_time"] == 6 * TS
    assert m["max_abs_x_c"] == pytest.approx(1.05 * track)
    assert m["stabilized"] is False  # it ends at the origin, upright: the stop still makes it a failure
    inside = run_metrics(Trajectory(_columns(np.clip(x, -0.999 * track, 0.999 * track))), track, TS)
    assert inside["end_stop_contacts"] == 0 and inside["end_stop_time"] == 0.0
    assert inside["stabilized"] is True


def test_a_run_starting_at_the_stop_starts_with_a_contact_and_nan_is_not_at_the_stop() -> None:
    x = np.array([1.0, 1.0, 0.5, math.nan, 0.5])
    m = run_metrics(Trajectory(_columns(x)), 1.0, TS)
    assert m["end_stop_contacts"] == 1 and m["end_stop_time"] == 2 * TS


def test_without_a_known_track_the_end_stop_metrics_are_none() -> None:
    m = run_metrics(Trajectory(_columns(np.array([5.0]))))
    assert m["end_stop_contacts"] is None and m["end_stop_time"] is None
    assert m["stabilized"] is True  # nothing known, nothing claimed (as before)
    # the run's own configuration in the metadata gives the track and the period
    cfg = {"config": {"plant_params": {"track_half_length": 1.0}, "control_period": TS}}
    m = run_metrics(Trajectory(_columns(np.array([5.0])), cfg))
    assert m["end_stop_contacts"] == 1 and m["end_stop_time"] == TS


@pytest.mark.parametrize("seed", range(4))
def test_block_wise_end_stop_metrics_equal_the_whole_run(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(scale=0.05, size=3000))
    x = 1.2 * np.sin(x) * (1 + 0.1 * rng.normal(size=x.size))
    cols = _columns(x)
    whole = run_metrics(Trajectory(cols), 1.0, TS)
    assert whole["end_stop_contacts"] > 2
    stop = np.abs(cols["x_c"]) >= 1.0
    edges = np.flatnonzero(stop[1:] != stop[:-1]) + 1  # cut exactly at contacts too
    cuts = np.unique(np.concatenate([rng.choice(np.arange(1, x.size), 20), edges[:6]]))
    acc = MetricsAccumulator(1.0, TS)
    for a, b in zip([0, *cuts], [*cuts, cols["t"].size], strict=True):
        acc.add({k: v[a:b] for k, v in cols.items()})
    assert acc.result() == whole


def _small_track(track: float = 0.2) -> PlantParams:
    return PlantParams(track_half_length=track)


def test_a_mujoco_run_into_the_stop_is_counted_and_not_a_success() -> None:
    """The issue's case: a 0.2-m track, the cart reached 0.209 m, no event."""
    m = simulate(RunConfig(plant_params=_small_track(), duration=20.0, control_period=0.002)).metrics
    assert m["max_abs_x_c"] > 0.2
    assert m["end_stop_contacts"] >= 1 and m["end_stop_time"] > 0.0
    assert m["stabilized"] is False


def test_the_default_run_never_touches_the_stop() -> None:
    m = simulate(RunConfig(duration=13.0)).metrics
    assert m["switch_time"] == pytest.approx(11.808, abs=5e-4)
    assert m["end_stop_contacts"] == 0 and m["end_stop_time"] == 0.0


# --- the SNF plant holds the cart at its track ----------------------------------------------------


def _drive(plant: SNFPlant, v: float, periods: int, x0: ExplicitState) -> list:
    plant.reset(x0)
    return [plant.step(0.0, v) for _ in range(periods)]


def test_the_snf_plant_stops_the_cart_at_the_track_with_the_impulse_on_the_pendulum() -> None:
    ph = Physical()
    free = SNFPlant(ph, 0.001, 4)
    bounded = SNFPlant(ph, 0.001, 4, track_half_length=0.1)
    x0 = ExplicitState(0.3, 0.0, 0.0, 0.5)  # moving right at 0.5 m/s: reaches 0.1 m after 0.2 s
    a = _drive(free, 0.0, 400, x0)
    b = _drive(bounded, 0.0, 400, x0)
    assert a[-1].x.x_c == pytest.approx(0.2) and b[-1].x.x_c == 0.1  # exactly at the stop
    assert b[-1].x.x_c_dot == 0.0
    assert max(m.x.x_c for m in b) == 0.1
    hit = next(k for k, m in enumerate(b) if m.x.x_c == 0.1)
    # up to the hit the rail changes nothing; at the hit theta_dot jumps by cos(theta) u / l
    assert all(b[k].x == a[k].x for k in range(hit))
    jump = b[hit].x.theta_dot - a[hit].x.theta_dot
    assert jump == pytest.approx(math.cos(a[hit].x.theta) * 0.5 / ph.l, rel=0.05)
    # pushing into the stop does not move the cart; pulling away does
    c = SNFPlant(ph, 0.001, 4, track_half_length=0.1)
    c.reset(b[-1].x)
    assert all(c.step(0.0, 5.0).x.x_c == 0.1 for _ in range(50))
    assert c.step(0.0, -5.0).x.x_c < 0.1


def test_the_batch_snf_plant_stops_each_run_as_the_scalar_one() -> None:
    ph = Physical()
    starts = [ExplicitState(0.2, 0.0, 0.0, u) for u in (-0.8, -0.3, 0.0, 0.4, 1.1)]
    v = np.array([0.5, -2.0, 3.0, 1.0, -0.2])
    batch = SNFPlant(ph, 0.001, 4, track_half_length=0.15, batch_size=len(starts))
    batch.reset(ExplicitState(*(np.array([s[j] for s in starts]) for j in range(4))))
    rows = [batch.step(np.zeros(5), v) for _ in range(300)]
    for i, s in enumerate(starts):
        one = _drive(SNFPlant(ph, 0.001, 4, track_half_length=0.15), float(v[i]), 300, s)
        for k in (0, 50, 150, 299):
            got = tuple(float(c[i]) for c in rows[k].x)
            assert got == pytest.approx(tuple(one[k].x), rel=1e-12, abs=1e-15)
    assert np.all(np.abs(rows[-1].x.x_c) <= 0.15)


def test_a_snf_run_respects_the_plant_files_track(tmp_path) -> None:
    """The issue's case: ``--plant snf`` stabilised at 0.457 m on a 0.2-m track."""
    m = simulate(RunConfig(plant="snf", plant_params=_small_track(), duration=20.0)).metrics
    assert m["max_abs_x_c"] <= 0.2
    assert m["end_stop_contacts"] >= 1 and m["stabilized"] is False
    default = simulate(RunConfig(plant="snf", duration=10.0)).metrics  # 1-m track: never reached
    assert default["switch_time"] == pytest.approx(8.563, abs=5e-4) and default["end_stop_contacts"] == 0


@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan])
def test_the_snf_plant_refuses_a_track_it_cannot_model(bad: float) -> None:
    from cartpole_mj.core.params import ParameterError

    with pytest.raises(ParameterError, match="track_half_length"):
        SNFPlant(Physical(), 0.001, track_half_length=bad)


# --- reported by run and by sweeps ---------------------------------------------------------------


@pytest.mark.parametrize("plant", ["mujoco", "snf"])
def test_run_reports_the_contacts_in_json_and_text(tmp_path, capsys, plant: str) -> None:
    pf = tmp_path / "track.toml"
    pf.write_text("[plant]\ntrack_half_length = 0.2\n")
    args = ["run", "--plant", plant, "--plant-file", str(pf), "--duration", "20", "--control-period", "0.002"]
    assert main([*args, "--json"]) == 0
    out = capsys.readouterr()
    m = json.loads(out.out)
    assert m["end_stop_contacts"] >= 1 and m["end_stop_time"] > 0 and m["stabilized"] is False
    assert "end stop" in out.err and "not a success" in out.err
    assert main(args) == 0
    text = capsys.readouterr().out
    assert f"{m['end_stop_contacts']} time" in text and "+-0.200 m" in text


def test_sweep_rows_at_the_stop_are_not_successes(tmp_path) -> None:
    from cartpole_mj.sweep import load_spec
    from cartpole_mj.sweep.runner import run_chunk

    spec = tmp_path / "stops.toml"
    spec.write_text('[sweep]\nname = "stops"\nseed = 1\nbatch_size = 16\n'
                    '[base]\nduration = 14.0\ncontrol_period = 0.002\n'
                    '[grid]\ntrack_half_length = [0.2, 1.0]\n'
                    'theta_dot0 = [0.0174533, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.08]\n')
    scenarios = load_spec(spec).scenarios()
    batch = run_chunk(scenarios, "batch")
    picked = [i for i, s in enumerate(scenarios) if s.params["theta_dot0"] in (0.0174533, 0.08)]
    loop = run_chunk([scenarios[i] for i in picked], "loop")  # the per-run loop: one run of each kind
    assert {r["engine"] for r in batch} == {"batch"} and len(loop) == 4
    for rows in (batch, loop):
        short = [r for r in rows if r["track_half_length"] == 0.2]
        assert all(r["end_stop_contacts"] >= 1 and r["end_stop_time"] > 0 for r in short)
        assert not any(r["success"] for r in short)
        assert any(r["max_abs_x_c"] > 0.2 for r in short)
        full = [r for r in rows if r["track_half_length"] == 1.0]
        assert all(r["end_stop_contacts"] == 0 for r in full) and any(r["success"] for r in full)
    assert [batch[i]["end_stop_contacts"] for i in picked] == [r["end_stop_contacts"] for r in loop]


def test_every_engine_counts_the_same_contacts(tmp_path, capsys) -> None:
    """Kept rows, no rows (``run`` without ``--out``) and rows streamed to ``--out``: one count."""
    pf = tmp_path / "track.toml"
    pf.write_text("[plant]\ntrack_half_length = 0.25\n")
    args = ["run", "--plant-file", str(pf), "--duration", "20", "--control-period", "0.002", "--json"]
    assert main(args) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main([*args, "--out", str(tmp_path / "out")]) == 0
    streamed = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "out" / "metrics.json").read_text())
    kept = simulate(RunConfig(plant_params=_small_track(0.25), duration=20.0, control_period=0.002)).metrics
    assert plain["end_stop_contacts"] >= 1
    for m in (streamed, saved, kept):
        assert (m["end_stop_contacts"], m["end_stop_time"], m["max_abs_x_c"], m["stabilized"]) == (
            plain["end_stop_contacts"], plain["end_stop_time"], plain["max_abs_x_c"], False)
