"""Recordings checked for physical sense before any fit or replay (issue 21 item 3).

One check (:func:`cartpole_mj.sysid.recording.check_recording`) for ``identify`` and ``replay``: every
refusal is one line naming the column (and row), exit 2, nothing written, no fit run. After a fit, a
verdict from the residual against the recording's noise floor; JSON is strict.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import cartpole_mj.sysid.identify as identify_module
from cartpole_mj.cli import main
from cartpole_mj.core.jsonsafe import dumps
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.simulation.trajectory import Trajectory
from cartpole_mj.sysid.excite import excite
from cartpole_mj.sysid.identify import POOR_RATIO, identify, split_recording
from cartpole_mj.sysid.recording import check_recording, noise_floor
from cartpole_mj.sysid.replay import ReplayResult, replay
from tests.sysid_cases import THETA_Q, X_Q, positions_only
from tests.sysid_memo import IdentifyMemo

TRUE = dataclasses.replace(PlantParams(), m_p=0.3, r2=1.5, hinge_friction=0.005, rail_friction=0.3, kv=500.0)


def _strict(text: str):
    def refuse(name: str):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def clean() -> dict:
    """6 s of the excitation on TRUE, positions only (noise + quantisation), as a rig records it."""
    return positions_only(excite(TRUE, duration=6.0, seed=4).trajectory.columns, 4)


def _save(cols: dict, path: Path) -> Path:
    Trajectory({k: np.asarray(v, dtype=float) for k, v in cols.items()}).save(path)
    return path


@pytest.fixture
def no_fit(monkeypatch: pytest.MonkeyPatch) -> list:
    """Any fit or replay rollout fails the test (the checks must come first)."""
    calls: list = []

    def forbidden(*args, **kwargs):
        calls.append(1)
        raise AssertionError("a fit ran before the input was refused")

    monkeypatch.setattr(identify_module, "_fit", forbidden)
    monkeypatch.setattr(identify_module, "_rollout", forbidden)
    import cartpole_mj.plant.mujoco_batch as mb

    monkeypatch.setattr(mb, "MuJoCoBatchPlant", forbidden)
    return calls


def _corrupt(cols: dict, kind: str) -> dict:
    c = {k: np.array(v, dtype=float) for k, v in cols.items()}
    n = len(c["t"])
    k = n // 2
    if kind == "x_c 50 m":
        c["x_c"] = c["x_c"] + 50.0
    elif kind == "x_c outside by 10 %":
        c["x_c"][k] = 1.1
    elif kind == "theta 1e300":
        c["theta"][k] = 1e300
    elif kind == "theta spike":
        c["theta"][k] += 2.0
    elif kind == "theta in degrees":
        c["theta"] = np.degrees(c["theta"])
    elif kind == "x_c slip":  # an encoder that skipped counts
        c["x_c"][k:] += 0.3
    elif kind == "theta NaN":
        c["theta"][k] = np.nan
    elif kind == "x_c inf":
        c["x_c"][k] = -np.inf
    elif kind == "t NaN":
        c["t"][k] = np.nan
    elif kind == "v_bar gap":
        c["v_bar"][k] = np.nan
    elif kind == "v_bar 50 m/s":
        c["v_bar"][k] = 50.0
    elif kind == "t backwards":
        c["t"][k] = c["t"][k - 2]
    elif kind == "t jitter":
        c["t"][k:] += 0.4 * (c["t"][1] - c["t"][0])
    elif kind == "period 1 s":
        c["t"] = c["t"] * 200.0
    elif kind == "velocity 1e6":
        c["x_c_dot"] = np.zeros(n)
        c["x_c_dot"][k] = 1e6
        c["theta_dot"] = np.zeros(n)
    elif kind == "all v_bar NaN":
        c["v_bar"][:] = np.nan
    elif kind == "two rows":
        c = {name: v[:2] for name, v in c.items()}
    else:  # pragma: no cover
        raise KeyError(kind)
    return c


CORRUPTIONS = {  # kind: what the error line names
    "x_c 50 m": "'x_c'", "x_c outside by 10 %": "outside the track", "theta 1e300": "'theta'",
    "theta spike": "'theta' jumps", "theta in degrees": "'theta'", "x_c slip": "'x_c' jumps",
    "theta NaN": "'theta' is not finite", "x_c inf": "'x_c' is not finite", "t NaN": "'t' is not finite",
    "v_bar gap": "'v_bar' has a gap", "v_bar 50 m/s": "velocity_limit", "t backwards": "'t'",
    "t jitter": "'t' is not evenly spaced", "period 1 s": "control period", "velocity 1e6": "'x_c_dot'",
    "all v_bar NaN": "'v_bar'", "two rows": "too short",
}


@pytest.mark.parametrize("kind", list(CORRUPTIONS))
def test_check_recording_names_the_column_and_row(clean: dict, kind: str) -> None:
    check_recording(clean, PlantParams())  # the clean recording passes
    with pytest.raises(ParameterError, match="RECORDING") as err:
        check_recording(_corrupt(clean, kind), PlantParams())
    text = str(err.value)
    assert CORRUPTIONS[kind] in text and "\n" not in text, text
    if kind not in ("x_c 50 m", "theta in degrees", "period 1 s", "all v_bar NaN", "two rows"):
        assert "row " in text, text


@pytest.mark.parametrize("kind", ["x_c 50 m", "theta 1e300", "theta NaN", "t jitter", "v_bar 50 m/s",
                                  "theta spike"])
@pytest.mark.parametrize("command", ["identify", "replay"])
def test_cli_refuses_absurd_recordings_before_any_fit(clean: dict, kind: str, command: str, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str],
                                                      no_fit: list) -> None:
    rec = _save(_corrupt(clean, kind), tmp_path / "rec.npz")
    plant = tmp_path / "plant.toml"
    args = ["identify", str(rec), "--out", str(plant)] if command == "identify" else ["replay", str(rec)]
    assert main([*args, "--json"]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and str(rec) in lines[0] and CORRUPTIONS[kind] in lines[0], cap.err
    assert cap.out == "" and not plant.exists() and not no_fit


def test_the_track_comes_from_the_plant_file(clean: dict, tmp_path: Path, capsys, no_fit) -> None:
    from cartpole_mj.schema import save_plant_file

    rec = _save(clean, tmp_path / "rec.npz")
    span = float(np.abs(clean["x_c"]).max())
    short = save_plant_file(dataclasses.replace(TRUE, track_half_length=0.5 * span), tmp_path / "short.toml")
    assert main(["replay", str(rec), "--plant-file", str(short)]) == 2
    assert "outside the track" in capsys.readouterr().err
    assert main(["identify", str(rec), "--out", str(tmp_path / "p.toml"),
                 "--base-plant-file", str(short)]) == 2
    assert "track_half_length" in capsys.readouterr().err and not (tmp_path / "p.toml").exists()
    far = {**clean, "x_c": clean["x_c"] + 1.2}  # a 2-m track's recording: fine for that plant only
    check_recording(far, dataclasses.replace(TRUE, track_half_length=2.0))
    with pytest.raises(ParameterError, match="outside the track"):
        check_recording(far, TRUE)


@pytest.mark.parametrize("name, content, expect", [
    ("rec.csv", "t,theta,x_c,v_bar\n0,3.14,0,0\n", ".parquet or .npz"),
    ("rec.txt", "", ".parquet or .npz"),
    ("rec", "", "(no suffix)"),
])
def test_an_unsupported_format_names_the_supported_ones(tmp_path: Path, capsys, name: str, content: str,
                                                        expect: str) -> None:
    path = tmp_path / name
    path.write_text(content)
    for args in (["identify", str(path), "--out", str(tmp_path / "p.toml")], ["replay", str(path)]):
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expect in err and "pickle" not in err, err
    assert not (tmp_path / "p.toml").exists()


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
def test_a_zero_row_recording_is_refused(tmp_path: Path, capsys, suffix: str, no_fit) -> None:
    empty = {c: np.zeros(0) for c in ("t", "theta", "x_c", "v_bar")}
    rec = _save(empty, tmp_path / f"rec{suffix}")
    for args in (["identify", str(rec), "--out", str(tmp_path / "p.toml")], ["replay", str(rec)]):
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "no rows" in err, err
    with pytest.raises(ParameterError, match="no rows"):
        identify([empty])


def test_a_non_numeric_or_ragged_column_is_refused(tmp_path: Path, capsys, clean: dict) -> None:
    rec = tmp_path / "rec.npz"
    np.savez(rec, t=clean["t"], theta=clean["theta"], x_c=clean["x_c"],
             v_bar=np.array(["a"] * len(clean["t"])))
    assert main(["replay", str(rec)]) == 2
    assert "'v_bar' is not numeric" in capsys.readouterr().err
    np.savez(rec, t=clean["t"], theta=clean["theta"][:-5], x_c=clean["x_c"], v_bar=clean["v_bar"])
    assert main(["replay", str(rec)]) == 2
    assert "'theta' has shape" in capsys.readouterr().err


@pytest.mark.parametrize("window, args, expect", [
    ("2.0", [], "held-out part"),  # 6 s: the fitting part holds 2 windows, the held-out 1.5 s < 2 s
    # 1-s windows fit, but the held-out 1.5 s minus a 120-period (0.6 s) delay lead holds none
    ("1.0", ["--fit", "m_p,actuation_delay", "--max-delay-periods", "120"], "held-out part"),
    ("0.5", ["--figure", "FIG"], "--figure"),  # the figure's 1-s windows with the delay lead
    ("0.0125", [], "not a whole number"),  # the held-out replay's windows must be whole periods
    ("5.0", [], "a recording"),  # the fitting part itself is too short
])
def test_a_short_held_out_part_fails_before_any_fit(clean: dict, tmp_path: Path, capsys, no_fit: list,
                                                    window: str, args: list[str], expect: str) -> None:
    cols = clean if window != "0.5" else {k: v[:int(3.2 / 0.005)] for k, v in clean.items()}
    rec = _save(cols, tmp_path / "rec.npz")
    args = [a.replace("FIG", str(tmp_path / "f.png")) for a in args]
    plant = tmp_path / "plant.toml"
    assert main(["identify", str(rec), "--out", str(plant), "--window", window, *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err and "window" in err, err
    assert not no_fit and not plant.exists() and not (tmp_path / "f.png").exists()


def test_noise_floor_finds_the_noise_and_the_quantisation(clean: dict) -> None:
    th, x = noise_floor(clean["theta"], "theta"), noise_floor(clean["x_c"], "x_c")
    assert th["step"] == pytest.approx(THETA_Q, rel=1e-6) and x["step"] == pytest.approx(X_Q, rel=1e-6)
    # noise 1e-3 rad / 1e-4 m plus the quantisation's q / sqrt(12)
    assert th["floor"] == pytest.approx(np.hypot(1e-3, THETA_Q / np.sqrt(12)), rel=0.15)
    assert x["floor"] == pytest.approx(np.hypot(1e-4, X_Q / np.sqrt(12)), rel=0.15)
    still = np.round(np.full(500, 0.1234) / X_Q) * X_Q
    still[::7] += X_Q  # a quantised reading flickering between two counts
    q = noise_floor(still, "x_c")
    assert q["step"] == pytest.approx(X_Q) and q["floor"] >= X_Q / np.sqrt(12) * 0.999


BASE = dataclasses.replace(TRUE, m_p=0.25, kv=400.0)
"""The plant a user starts from: TRUE's structure, two fields off (fitted: m_p, kv)."""


def _backlash(x: np.ndarray, width: float) -> np.ndarray:
    """A belt's play: the measured position follows only once the true one leaves the dead band."""
    y = np.empty_like(x)
    y[0] = x[0]
    for i in range(1, len(x)):
        y[i] = min(max(y[i - 1], x[i] - width / 2), x[i] + width / 2)
    return y


def _recording(true: PlantParams, backlash: float = 0.0) -> dict:
    cols = dict(excite(true, duration=4.0, seed=5).trajectory.columns)
    if backlash:
        cols["x_c"] = _backlash(cols["x_c"], backlash)
    return positions_only(cols, 5)


@pytest.fixture(scope="module")
def mismatch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A plant with 20 ms of actuation delay the fit does not model."""
    rec = _recording(dataclasses.replace(TRUE, actuation_delay=0.02))
    return _save(rec, tmp_path_factory.mktemp("mm") / "rec.parquet")


def _fit(cols: dict):
    return identify([split_recording(cols)[0]], BASE, ("m_p", "kv"), window=1.0)


@pytest.fixture(scope="module")
def right_fit():
    """The fit of the right model (the recording of TRUE, m_p and kv fitted), shared by the tests that
    look at it."""
    return _fit(_recording(TRUE))


def test_the_right_model_is_good(right_fit) -> None:
    res = right_fit
    assert res.verdict == "good" and res.noise_ratio < 1.5, res.noise_ratio
    d = res.as_dict()
    assert d["verdict"] == "good" and d["noise_ratio"] == res.noise_ratio and d["poor_ratio"] == POOR_RATIO
    assert d["noise_floor"]["theta"] == res.noise_theta > 1e-3  # the 1e-3 rad noise + quantisation


@pytest.mark.parametrize("true, backlash", [
    (dataclasses.replace(TRUE, actuation_delay=0.02), 0.0),  # an unmodelled actuation delay
    (dataclasses.replace(TRUE, measurement_delay=0.015), 0.0),  # a second (sensor) delay
    (TRUE, 0.004),  # 4 mm of belt backlash between the cart and its encoder
], ids=["actuation-delay", "measurement-delay", "backlash"])
def test_a_structural_mismatch_is_poor(true: PlantParams, backlash: float) -> None:
    res = _fit(_recording(true, backlash))
    assert res.verdict == "poor" and res.noise_ratio > POOR_RATIO, res.noise_ratio
    assert res.as_dict()["verdict"] == "poor"


def test_cli_poor_fit_exits_non_zero_unless_accepted(mismatch: Path, tmp_path: Path, capsys) -> None:
    from cartpole_mj.schema import save_plant_file

    base = save_plant_file(BASE, tmp_path / "base.toml")
    plant = tmp_path / "plant.toml"
    args = ["identify", str(mismatch), "--out", str(plant), "--base-plant-file", str(base), "--fit", "m_p,kv"]
    with IdentifyMemo().installed() as memo:  # the same fit twice: the second command takes it
        assert main([*args, "--json"]) == 3
        cap = capsys.readouterr()
        out = _strict(cap.out)
        assert out["verdict"] == "poor" and out["noise_ratio"] > POOR_RATIO and out["plant_file"] is None
        assert not plant.exists() and len(cap.err.strip().splitlines()) == 1 and "poor model" in cap.err
        assert main([*args, "--accept-poor"]) == 0
    assert (memo.fits, memo.hits) == (1, 1)
    text = capsys.readouterr().out
    assert "verdict: poor" in text and "POOR MODEL" in text and plant.is_file()


def test_json_never_holds_infinity_or_nan(monkeypatch: pytest.MonkeyPatch, clean: dict, tmp_path: Path,
                                          capsys) -> None:
    text = dumps({"a": float("inf"), "b": [1.0, np.float64("nan")], "c": {"d": -np.inf, "e": np.int64(3)},
                  "f": (np.float32(2.5),)})
    out = _strict(text)
    assert out["a"] is None and out["b"] == [1.0, None] and out["c"] == {"d": None, "e": 3}
    assert out["f"] == [2.5]
    assert set(out["null_reasons"]) == {"a", "b[1]", "c.d"} and "inf" in out["null_reasons"]["a"]
    assert _strict(dumps(float("nan"))) == {"value": None, "null_reasons": {".": "not finite: nan"}}
    # a replay whose rollout diverged: the CLI prints null with the reason, never Infinity
    import cartpole_mj.sysid.replay as replay_module

    monkeypatch.setattr(replay_module, "replay", lambda *a, **k: ReplayResult(
        float("inf"), float("nan"), (float("inf"),), (float("nan"),), 2.0, 0.005, "estimated"))
    rec = _save(clean, tmp_path / "rec.npz")
    assert main(["replay", str(rec), "--json"]) == 0
    out = _strict(capsys.readouterr().out)
    assert out["rms_theta"] is None and out["window_rms_x_c"] == [None]
    assert out["null_reasons"]["rms_theta"] == "not finite: inf"


def test_replay_of_the_clean_recording_is_strict_json(clean: dict, tmp_path: Path, capsys) -> None:
    rec = _save(clean, tmp_path / "rec.npz")
    assert main(["replay", str(rec), "--json", "--window", "1"]) == 0
    out = _strict(capsys.readouterr().out)
    assert out["windows"] == 6 and "null_reasons" not in out
    assert replay(clean, PlantParams(), 1.0).rms_theta == pytest.approx(out["rms_theta"])


def test_a_recording_without_excitation_is_refused_before_any_fit(clean: dict, tmp_path: Path, capsys,
                                                                   no_fit: list) -> None:
    """Nothing moved above the noise floor (a rig that never moved; the review's flat recording): no
    parameter can be seen, so there is nothing to fit, not a precise fit."""
    flat = {k: np.asarray(v, dtype=float).copy() for k, v in clean.items()}
    for c in ("x_c", "v_bar", "x_c_dot", "theta_dot"):
        if c in flat:
            flat[c][:] = 0.0
    flat["theta"][:] = math.pi
    with pytest.raises(ParameterError, match="no excitation"):
        identify([split_recording(flat)[0]], BASE, ("m_p", "kv"), window=1.0)
    rc = main(["identify", str(_save(flat, tmp_path / "flat.parquet")), "--out", str(tmp_path / "p.toml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no excitation" in err[0]
    assert not (tmp_path / "p.toml").exists() and no_fit == []


def test_a_field_the_recording_cannot_tell_is_unidentifiable_and_the_fit_poor(right_fit) -> None:
    """A fitted field the residuals do not depend on (a zero Jacobian column), or only in a fixed
    combination with another (collinear columns), gets an unbounded interval, is listed as
    unidentifiable, and makes the verdict poor; the others keep finite sigmas."""
    from cartpole_mj.sysid.identify import Identification, _sigmas

    rng = np.random.default_rng(0)
    J = rng.normal(size=(200, 5))
    J[:, 1] = 0.0  # field "b": no effect at all
    J[:, 3] = 2.0 * J[:, 2]  # "c" and "d": only their combination is seen
    sig, bad = _sigmas(J, 1.0, 4, ("a", "b", "c", "d"))
    assert bad == ("b", "c", "d")
    assert math.isfinite(sig[0]) and all(math.isinf(v) for v in sig[1:4])
    res = right_fit
    assert res.verdict == "good" and res.unidentifiable == ()
    blind = Identification(**{**res.__dict__, "unidentifiable": ("kv",)})
    assert blind.verdict == "poor"
    out = _strict(dumps({**blind.as_dict(), "x": math.inf}))
    assert out["unidentifiable"] == ["kv"] and out["x"] is None
