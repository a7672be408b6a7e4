"""``identify`` with its defaults (issue 22 items 1-4): hidden plants no one tuned for.

The hidden plants are variations of the independent MJCF (``tests/sysid_hidden.py``: capsule rod +
tip mass, dry and viscous friction on both joints, a P velocity actuator, 2- and 4-ms command delay),
recorded positions only, noisy and quantised. ``identify`` gets no option: it must find the delay,
the rod and both frictions itself, state its scale, give the identifiable combinations with
intervals, and say when the model is poor (a drive with backlash, outside the fitted model).
The CI versions use 6-s recordings at 5 ms; the slow versions 20 s at 1 kHz through the CLI.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.combinations import relative_errors
from cartpole_mj.sysid.identify import identify, split_recording
from cartpole_mj.sysid.linear import linear_fit
from cartpole_mj.sysid.replay import replay
from tests.sysid_hidden import HIDDEN_PLANTS, hidden_recording, hidden_truth, identify_cli_defaults, save

CORE = ("l_eq", "mass_ratio", "kv_per_mass", "hinge_damping_per_inertia", "actuation_delay")
"""Combinations a 6-s multisine pins within 5 % (the rail's viscous and dry terms need the plateaus)."""


@pytest.fixture(scope="module")
def short_a():
    """A 6-s recording of hidden plant A at 1 kHz (2-ms delay)."""
    return hidden_recording(HIDDEN_PLANTS["A"], 1, 6.0, 0.001, plateaus=False)


@pytest.fixture(scope="module")
def fitted_a(short_a, tmp_path_factory):
    """The defaults' fit of plant A: ``identify REC --out F`` with no option (the CLI on the saved
    recording; it splits off the same held-out part and calls :func:`identify` with the defaults: base
    ``PlantParams()``, no measured length or ``m_c``, window 1 s). One fit for the library's result
    (captured from the CLI's call), the CLI's text and its plant file."""
    import contextlib
    import io

    import cartpole_mj.sysid.identify as ident
    from cartpole_mj.cli import main

    calls = []

    def spy(*args, **kwargs):
        calls.append((args, kwargs, ident_identify(*args, **kwargs)))
        return calls[-1][2]

    ident_identify = ident.identify
    tmp = tmp_path_factory.mktemp("fitted_a")
    rec, out, text = save(short_a, tmp / "rec.npz"), tmp / "plant.toml", io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(text):
        mp.setattr(ident, "identify", spy)
        code = main(["identify", str(rec), "--out", str(out)])
    (args, kwargs, res), = calls
    head, held = split_recording(short_a)
    # the defaults, as the library's identify([head], None, window=1.0) takes them
    assert args[1:4] == (PlantParams(), None, 1.0) and args[4] is None, args[1:]
    assert kwargs["m_c_known"] is False and kwargs["length_known"] is False, kwargs
    assert all(np.array_equal(args[0][0][k], head[k], equal_nan=True) for k in head)
    return res, held, code, text.getvalue(), out.is_file()


def test_linear_start_at_the_true_delay_is_close() -> None:
    """The linear start (one per candidate delay) is within 10 % on the mass ratio, kv per mass and
    l_eq at the true delay (6 s, no plateaus), and its best candidate is the total latency (delay +
    loop lag) or near."""
    h = HIDDEN_PLANTS["B"]
    rec = hidden_recording(h, 2, 6.0, 0.001, plateaus=False)
    lin = linear_fit([rec], PlantParams(), 0.001, tuple(range(11)))
    err = relative_errors(lin.starts[4], hidden_truth(h))
    assert max(err[k] for k in ("l_eq", "mass_ratio", "kv_per_mass")) < 0.10, err
    assert lin.delay_steps >= 4


def test_defaults_find_delay_rod_and_loop_of_a_hidden_plant(fitted_a) -> None:
    """No options: the delay (2 ms, scanned in physics timesteps), the rod, the loop; verdict good;
    relative scale stated; every combination with an interval around it."""
    res, held = fitted_a[:2]
    truth = hidden_truth(HIDDEN_PLANTS["A"])
    err = relative_errors(res.params, truth)
    for k in CORE:
        assert err[k] < 0.05, (k, err)
    assert res.params.actuation_delay == pytest.approx(0.002)
    assert set(res.estimates) == {"m_p", "m_rod", "r1", "r2", "hinge_friction", "rail_friction", "kv"}
    assert res.verdict == "good" and res.noise_ratio < 1.5, res.noise_ratio
    assert res.scale == "relative" and res.params.m_c == 1.0
    for k, (v, lo, hi) in res.combinations.items():
        if k not in ("ki_per_mass", "measurement_delay"):
            assert lo <= v <= hi and math.isfinite(hi), k
    assert res.structure["inner_loop"] == "p" and "BIC" in res.structure["criterion"]
    ident, default = replay(held, res.params, 1.0).rms_theta, replay(held, PlantParams(), 1.0).rms_theta
    assert ident <= 0.05 and ident <= 0.5 * default, (ident, default)
    d = res.as_dict()
    assert d["scale"]["reference"] == "relative" and "relative" in d["scale"]["note"]
    assert set(d["combinations"]["mass_ratio"]) == {"value", "ci95", "unit"}


def test_a_drive_with_backlash_gets_a_poor_verdict(fitted_a) -> None:
    """Outside the fitted model: 4 mm of slack between the velocity loop and the cart. Plant A without
    it is good (the fixture, 6 s); with it the residual is far above the noise, already on a 3-s
    recording (noise ratio 10.3 measured; 12.1 on 6 s, at 2.5 x the CPU: a shorter recording is the
    easier one to fit, so poor on 3 s is the stronger statement)."""
    h = dataclasses.replace(HIDDEN_PLANTS["A"], backlash=0.004)
    head, _ = split_recording(hidden_recording(h, 1, 3.0, 0.001, plateaus=False))
    res = identify([head], None, window=1.0, inner_loop="p", max_nfev=30)  # CI: no PI attempt
    assert res.verdict == "poor" and res.noise_ratio > 3.0, res.noise_ratio
    assert fitted_a[0].verdict == "good"


def test_a_long_recording_is_fitted_on_a_bounded_number_of_windows(short_a) -> None:
    """Any length: the windows of a residual evaluation are capped (evenly spread), so the time is
    bounded; the cap is stated (windows of windows_available)."""
    head, _ = split_recording(short_a)
    res = identify([head], PlantParams(), ("m_p", "kv"), window=0.5, max_fit_steps=2000, max_nfev=4)
    assert res.windows == 4 and res.windows_available == 9, (res.windows, res.windows_available)


def test_cli_defaults_state_the_scale_and_the_structure(tmp_path, capsys, short_a, fitted_a) -> None:
    """`identify REC --out F` with no options (the fixture's run): text says RELATIVE and the
    criterion; --json has scale, combinations and structure; --mc makes the scale m_c."""
    from cartpole_mj.cli import main

    _, _, code, text, written = fitted_a
    assert code == 0
    assert "RELATIVE" in text and "BIC" in text and "mass_ratio" in text and written
    rec = save(short_a, tmp_path / "rec.npz")
    out = tmp_path / "plant.toml"
    # CI: a cheap fit without the delay and the frictions: poor, and said so (exit 3, nothing written)
    assert main(["identify", str(rec), "--out", str(out), "--mc", "1.0", "--json", "--fit",
                 "m_p,m_rod,kv"]) == 3
    d = json.loads(capsys.readouterr().out)
    assert d["verdict"] == "poor" and d["plant_file"] is None and not out.exists()
    assert d["scale"]["reference"] == "m_c" and "mass_ratio" in d["combinations"]
    assert set(d["combinations"]["mass_ratio"]) == {"value", "ci95", "unit"}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(HIDDEN_PLANTS))
def test_cli_no_options_on_20_s_at_1_khz(tmp_path, capsys, name) -> None:
    """Slow, the issue's judgement: 20-s plateau excitations at 1 kHz, `identify REC --out F --json`
    with no other option: held-out rms_theta <= 0.05 rad and <= half the default plant's, every
    identifiable combination within 5 %, the delay exact, verdict good."""
    from cartpole_mj.schema import load_plant_file

    h = HIDDEN_PLANTS[name]
    d, out = identify_cli_defaults(h, tmp_path, capsys)
    err = relative_errors(load_plant_file(out), hidden_truth(h))
    assert all(v < 0.05 for v in err.values()), err
    assert d["verdict"] == "good"


@pytest.mark.slow
def test_backlash_at_1_khz_is_poor_and_writes_nothing(tmp_path, capsys) -> None:
    """Slow: the backlash plant at 1 kHz through the CLI: exit 3, no plant file, the verdict on stderr."""
    from cartpole_mj.cli import main

    h = dataclasses.replace(HIDDEN_PLANTS["B"], backlash=0.004)
    rec = save(hidden_recording(h, 1, 20.0, 0.001), tmp_path / "rec.npz")
    assert main(["identify", str(rec), "--out", str(tmp_path / "p.toml")]) == 3
    assert "poor model" in capsys.readouterr().err and not (tmp_path / "p.toml").exists()


def test_fit_uses_every_window_start_state_and_is_deterministic(short_a) -> None:
    """Two identical calls give identical estimates (no thread-order dependence in the rollouts)."""
    head, _ = split_recording(short_a)
    a = identify([head], PlantParams(), ("m_p", "kv"), window=1.0, max_nfev=6)
    b = identify([head], PlantParams(), ("m_p", "kv"), window=1.0, max_nfev=6, nthread=1)
    assert a.estimates == b.estimates
    assert np.isfinite(a.rms_theta)


def test_help_states_the_scale_ambiguity(capsys) -> None:
    from cartpole_mj.cli import main

    with pytest.raises(SystemExit):
        main(["identify", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "cannot tell one overall mass scale" in text and "RELATIVE" in text and "BIC" in text
