"""What ``cartpole-mj rig`` prints about the scheme: the stabiliser's real name, only what the mode runs."""

from __future__ import annotations

from cartpole_mj.cli import main


def test_rig_stabilizer_mode_prints_the_stabiliser_only(emulator, capsys):
    code = main(["rig", "--host", "127.0.0.1", "--port", str(emulator), "--arm", "--mode", "stabilizer",
                 "--stabilizer", "lqr", "--theta0", "0.05", "--theta-dot0", "0", "--duration", "1"])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    assert out[0].startswith("scheme=explicit mode=stabilizer stabilizer=lqr design=plant rig=127.0.0.1:")
    assert "swingup=" not in out[0] and "default" not in out[0]
    assert "switch" not in out[1] and "stabilized: True" in out[1]


def test_rig_full_mode_names_both_laws_and_the_switch(emulator, capsys):
    code = main(["rig", "--host", "127.0.0.1", "--port", str(emulator), "--arm", "--duration", "0.3"])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    assert out[0].startswith("scheme=explicit swingup=thesis stabilizer=pid-pbc design=plant")
    assert out[1].startswith("  switch to stabiliser: never")
