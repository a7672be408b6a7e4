"""``identify`` without a measured pendulum length (issue 22): a short and a long pendulum, no base file.

A positions-only recording sees the pendulum through ``l_eq = I / (m h)`` and ``m h / M`` only, so
without a measured ``l`` one of ``m_p, m_rod, l`` is a convention (``identify.length_rule``): the
default ``l`` is kept while the recorded ``l_eq`` is within its reach, else ``l`` is fitted with
``m_rod`` held (the equivalent point mass). Every identifiable combination must come out right
either way; ``mass_ratio`` only for a plant that is the convention (a point mass here).
The CI versions use 6-s recordings at 5 ms of the project's plant; the slow ones 20 s at 1 kHz of
rod + tip MJCFs (``tests/sysid_hidden.py::HIDDEN_LENGTHS``) through the CLI with no option.
"""

from __future__ import annotations

import json

import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.combinations import equivalent_point_mass, relative_errors
from cartpole_mj.sysid.excite import excite
from cartpole_mj.sysid.identify import identify, length_rule, split_recording
from cartpole_mj.sysid.linear import length_in_reach, linear_fit
from cartpole_mj.sysid.replay import replay
from tests.sysid_cases import positions_only
from tests.sysid_hidden import (
    HIDDEN_LENGTHS,
    HIDDEN_PLANTS,
    hidden_recording,
    hidden_truth,
    identify_cli_defaults,
    save,
)

TS = 0.005
SHORT = PlantParams(l=0.22, m_p=0.12, r1=0.02, r2=0.9, hinge_friction=0.002, rail_friction=0.3, kv=380.0)
LONG = PlantParams(l=0.95, m_p=0.35, r1=0.05, r2=1.1, hinge_friction=0.006, rail_friction=0.35, kv=450.0,
                   actuation_delay=0.005)
"""Point-mass pendulums of other lengths than the default plant's 0.484 m (the convention's family)."""
CORE = ("l_eq", "mass_ratio", "static_moment_per_mass", "kv_per_mass", "actuation_delay")
"""Combinations a 6-s multisine pins (the rail's terms need the plateaus; the long pendulum's hinge
terms a longer free swing: 1-sigma 5-8 % here)."""


def _recording(p: PlantParams, seconds: float = 6.0, seed: int = 1) -> dict:
    r = excite(p, duration=seconds, control_period=TS, seed=seed)
    cols = positions_only(r.trajectory.columns, seed)
    return {c: cols[c] for c in ("t", "theta", "x_c", "v_bar")}


@pytest.fixture(scope="module", params=["short", "long"])
def pendulum(request):
    p = SHORT if request.param == "short" else LONG
    return p, _recording(p)


def test_the_linear_start_fits_l_only_outside_the_default_length_s_reach(pendulum) -> None:
    """The rule: a recorded l_eq outside [2/3, 1] x the assumed l (0.22 m, 0.95 m) gets l fitted, its
    start within 2 % (a point mass: l = l_eq); a measured l (length="base") is kept."""
    p, rec = pendulum
    lin = linear_fit([rec], PlantParams(), TS, (0, 5), length="auto")
    assert lin.length_fitted and not length_in_reach(lin.l_eq, PlantParams().l)
    start = lin.starts[round(p.actuation_delay / 0.001)]
    assert start.l == pytest.approx(p.l, rel=0.02) and start.m_rod == 0.0
    assert linear_fit([rec], PlantParams(), TS, (0,), length="base").length_fitted is False


def test_a_default_length_rod_pendulum_keeps_the_assumed_l() -> None:
    """Plant A (the independent MJCF: rod + tip at 0.484 m, l_eq / l = 0.95) is within the default l's
    reach: l stays, the rod's share follows from l_eq (today's behaviour, mass ratio right)."""
    rec = hidden_recording(HIDDEN_PLANTS["A"], 1, 3.0, TS, plateaus=False)
    lin = linear_fit([rec], PlantParams(), TS, (0,), length="auto")
    assert not lin.length_fitted and length_in_reach(lin.l_eq, 0.484)


def test_defaults_without_a_length_identify_a_short_and_a_long_pendulum(pendulum) -> None:
    """``identify`` with the default fields and no measured l (the delay given, CI): l fitted in place
    of m_rod, every core combination within 5 %, verdict good, the held-out replay <= 0.05 rad and
    <= half the default plant's; the output says what was fixed by convention."""
    p, rec = pendulum
    head, held = split_recording(rec)
    base = PlantParams(actuation_delay=p.actuation_delay)
    res = identify([head], base, window=1.0, delay_periods=(), max_nfev=20, length_known=False)
    assert "l" in res.estimates and "m_rod" not in res.estimates
    err = relative_errors(res.params, p)
    assert max(err[k] for k in CORE) < 0.05, err
    assert res.verdict == "good", res.noise_ratio
    ident, default = replay(held, res.params, 1.0).rms_theta, replay(held, PlantParams(), 1.0).rms_theta
    assert ident <= 0.05 and ident <= 0.5 * default, (ident, default)
    ln = res.as_dict()["length"]
    assert ln["fixed_by_convention"] == ["m_rod"] and ln["source"].startswith("fitted")
    assert ln["l"] == pytest.approx(p.l, rel=0.05)


def test_the_equivalent_point_mass_moves_as_the_rod_pendulum() -> None:
    """Why l cannot be told without a measurement: a rod + tip pendulum and its equivalent point mass
    (same l_eq and m h / M) follow the same command identically, and every combination but the mass
    ratio is the same."""
    import numpy as np

    from cartpole_mj.core.coords import ExplicitState
    from cartpole_mj.simulation.rollout import open_loop_rollout

    rod = hidden_truth(HIDDEN_LENGTHS["L"])
    pm = equivalent_point_mass(rod)
    err = relative_errors(pm, rod)
    assert max(v for k, v in err.items() if k != "mass_ratio") < 1e-9 and err["mass_ratio"] > 0.05
    t = np.arange(1500) * TS
    v = 0.4 * np.sin(2 * np.pi * 0.8 * t) + 0.2 * np.sin(2 * np.pi * 2.3 * t)
    one = np.ones(2)
    th, x = open_loop_rollout([rod, pm], TS, ExplicitState(2.0 * one, 0 * one, 0 * one, 0 * one),
                              np.vstack([v, v]))
    assert np.max(np.abs(th[0] - th[1])) < 1e-6 and np.max(np.abs(x[0] - x[1])) < 1e-8


def test_length_rule_states_the_three_cases() -> None:
    base = PlantParams()
    assert length_rule(base, True, False, 0.4)["fixed_by_convention"] == []
    kept = length_rule(base, False, False, 0.46)
    assert kept["fixed_by_convention"] == ["l"] and kept["source"].startswith("assumed")
    assert "--base-plant-file" in kept["note"]
    fitted = length_rule(base, False, True, 0.3)
    assert fitted["fixed_by_convention"] == ["m_rod"] and "point mass" in fitted["source"]


def test_cli_without_a_base_file_says_what_the_convention_fixed(tmp_path, capsys) -> None:
    """`identify REC --out F --fit ...` (CI: a cheap explicit fit set, which keeps the base's l): the
    text names the length's source and what was fixed by convention; with --base-plant-file the JSON's
    l is the file's (measured) and nothing is a convention."""
    from cartpole_mj.cli import main
    from cartpole_mj.schema import save_plant_file

    rec = save(_recording(SHORT, 4.0), tmp_path / "rec.npz")
    out = tmp_path / "plant.toml"
    fit = ["--fit", "m_p,kv", "--accept-poor"]
    assert main(["identify", str(rec), "--out", str(out), *fit]) == 0
    text = capsys.readouterr().out
    assert "length: l = 0.484 m, assumed" in text and "fixed by convention: l" in text
    known = save_plant_file(PlantParams(l=SHORT.l), tmp_path / "known.toml")
    argv = ["identify", str(rec), "--out", str(out), "--json", "--base-plant-file", str(known), *fit]
    assert main(argv) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["length"]["source"].startswith("base plant") and d["length"]["l"] == SHORT.l
    assert d["length"]["fixed_by_convention"] == []


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(HIDDEN_LENGTHS))
def test_cli_no_options_on_a_short_and_a_long_rod_pendulum(tmp_path, capsys, name) -> None:
    """Slow, the issue's judgement without a base file: rod + tip MJCFs of 0.27 m and 0.8 m, 20-s
    plateau excitations at 1 kHz, `identify REC --out F --json` and nothing else: held-out rms_theta
    <= 0.05 rad and <= half the default plant's, every identifiable combination within 5 % (the mass
    ratio within the convention's bound: a point mass of the same motion has 0-25 % less pendulum
    mass), verdict good."""
    from cartpole_mj.schema import load_plant_file

    h = HIDDEN_LENGTHS[name]
    d, out = identify_cli_defaults(h, tmp_path, capsys)
    held = d["held_out"]
    truth, est = hidden_truth(h), load_plant_file(out)
    err = relative_errors(est, truth)
    print(json.dumps({"errors": err, "held_out": held, "noise_ratio": d["noise_ratio"], "l": est.l,
                      "cpu": d["timing"]}))  # the measured numbers (pytest -s)
    assert all(v < 0.05 for k, v in err.items() if k != "mass_ratio"), err
    m, m_true = est.pendulum_mass / est.m_c, truth.pendulum_mass / truth.m_c
    assert 0.75 * m_true <= m <= 1.02 * m_true, (m, m_true)
    assert d["verdict"] == "good" and d["length"]["fixed_by_convention"] == ["m_rod"]
