"""The excitation's constant-speed plateaus (``excite(..., plateaus=True)``, ``excite --plateaus``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cartpole_mj.sysid.excite import PLATEAU_ACCELERATION, PLATEAU_SPEEDS, multisine_reference, plateau_moves

TS = 0.005


def test_plateau_moves_cruise_at_each_speed_inside_the_track() -> None:
    amplitude, speed = 0.6, 1.95
    x = plateau_moves(TS, amplitude, speed)
    v = np.diff(np.r_[0.0, x]) / TS
    assert np.abs(x).max() <= amplitude + 1e-12 and x[-1] == 0.0
    assert np.abs(v).max() <= speed * (1 + 1e-9)
    assert np.abs(np.diff(v)).max() / TS <= PLATEAU_ACCELERATION * (1 + 1e-6)
    for f in PLATEAU_SPEEDS:  # at least 0.3 s of cruise at each speed
        assert np.sum(np.abs(np.abs(v) - f * speed) < 1e-9) * TS > 0.3, f
    low = np.abs(np.abs(v) - PLATEAU_SPEEDS[0] * speed) < 1e-9
    assert set(np.sign(v[low])) == {-1.0, 1.0}  # the low speed in both directions


def test_reference_with_plateaus_keeps_the_multisine_and_the_free_swing() -> None:
    plain = np.array(multisine_reference(14.0, TS, 0.6, 1.95, seed=1).values)
    ref = np.array(multisine_reference(14.0, TS, 0.6, 1.95, seed=1, plateaus=True).values)
    t = np.arange(len(ref)) * TS
    assert np.abs(ref[t < 5.6]).max() > 0.1 and np.all(ref[t > 9.7] == 0.0)  # multisine, then the swing
    assert np.abs(ref).max() <= 0.6 and not np.array_equal(plain, ref)
    with pytest.raises(Exception, match="duration"):
        multisine_reference(6.0, TS, 0.6, 1.95, plateaus=True)


def test_cli_excite_plateaus(tmp_path, capsys) -> None:
    from cartpole_mj.cli import main

    assert main(["excite", "--out", str(tmp_path / "short"), "--duration", "4", "--plateaus"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "duration" in err and not (tmp_path / "short").exists()
    assert main(["excite", "--out", str(tmp_path / "ex"), "--duration", "10", "--plateaus", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)  # safe, inside the track, the top speed (0.65 x 3 m/s) reached
    assert out["safety"]["fault"] is None and out["max_abs_x_c"] < 0.65
    assert 1.8 < out["max_abs_x_c_dot"] < 1.96
