"""``cartpole-mj rig --robust`` on the lockstep emulator: the robust preset on the rig path."""

from __future__ import annotations

import json

from cartpole_mj.cli import main


def test_rig_robust_swings_up_from_the_hanging_rest(emulator, capsys):
    code = main(["rig", "--host", "127.0.0.1", "--port", str(emulator), "--arm", "--json", "--robust",
                 "--theta-dot0", "0", "--duration", "7"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(out) == 1
    m = json.loads(out[0])
    assert m["safety"]["fault"] is None
    assert m["stabilized"] is True and m["time_to_stabilize"] < 7.0 and m["n_switches_to_swingup"] == 0


def test_rig_energy_pumping_swings_up_from_the_hanging_rest(emulator, capsys):
    """``--swingup energy-pumping`` on the rig path (issue 13): same law and basin selector as ``run``."""
    code = main(["rig", "--host", "127.0.0.1", "--port", str(emulator), "--arm", "--json",
                 "--swingup", "energy-pumping", "--theta-dot0", "0", "--duration", "4"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(out) == 1
    m = json.loads(out[0])
    assert m["safety"]["fault"] is None
    assert m["stabilized"] is True and m["time_to_stabilize"] <= 3.0 and m["n_switches_to_swingup"] == 0
