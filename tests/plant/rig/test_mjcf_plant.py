"""The plant port over any MJCF file (``emulate --mjcf``): the independent model of tests/data served
as ``tests/sysid_cases.IndependentPlant`` steps it, and bad files named."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError
from cartpole_mj.plant.rig.mjcf_plant import MJCFPlant
from tests.sysid_cases import INDEPENDENT_TRUTH, INDEPENDENT_XML, TS, IndependentPlant


def _drive(plant, n: int = 300) -> np.ndarray:
    rows = [plant.reset(ExplicitState(math.pi - 0.2, 0.05, 0.3, 0.0))]
    if hasattr(plant, "enable"):  # the rig adapter: the loop enables it after the handshake
        plant.enable()
    for k in range(n):
        v_bar = 0.8 * math.sin(2 * math.pi * 1.3 * k * TS)
        rows.append(plant.step(v_bar, 0.0))
    return np.array([[m.t, *m.x, m.force] for m in rows])


def test_the_independent_mjcf_is_stepped_as_its_own_script_steps_it():
    ours = _drive(MJCFPlant(INDEPENDENT_XML, TS, CommandLimits(3.0, 30.0), delay_periods=2))
    ref = _drive(IndependentPlant(TS, delay_periods=2))
    assert np.array_equal(ours, ref)


def test_emulate_serves_an_mjcf_over_the_wire_format(tmp_path):
    """``RigEmulator(plant=MJCFPlant(...))`` (what ``emulate --mjcf`` runs) behind ``UDPPlant``, lockstep:
    the rows equal the direct steps."""
    from cartpole_mj.plant.rig.emulator import RigEmulator
    from cartpole_mj.plant.rig.udp_plant import UDPPlant

    limits = CommandLimits(INDEPENDENT_TRUTH.velocity_limit, INDEPENDENT_TRUTH.acceleration_limit)
    emu = RigEmulator(INDEPENDENT_TRUTH, TS, idle_timeout=0.5,
                      plant=MJCFPlant(INDEPENDENT_XML, TS, limits, delay_periods=2))
    thread = threading.Thread(target=emu.serve, kwargs={"sessions": 1}, daemon=True)
    thread.start()
    try:
        udp = UDPPlant(*emu.address, TS, limits, connect_timeout=30.0, stale_periods=5)
        got = _drive(udp, 100)
        udp.disable()
        udp.close()
    finally:
        emu.stop()
        thread.join(5)
        emu.close()
    want = _drive(MJCFPlant(INDEPENDENT_XML, TS, limits, delay_periods=2), 100)
    assert np.allclose(got[:, 1:5], want[:, 1:5], rtol=0, atol=0)


@pytest.mark.parametrize(("text", "what", "field"), [
    ("<mujoco><option timestep=\"0.001\"/><worldbody/></mujoco>", "slide joint named 'rail'", "mjcf"),
    ("<mujoco><worldbody/></mujoco>", "whole multiple", "control_period"),
    ("<mujoco", "cannot load", "mjcf"),
])
def test_a_bad_mjcf_is_one_error_naming_it(tmp_path, text, what, field):
    f = tmp_path / "bad.xml"
    f.write_text(text)
    with pytest.raises(ParameterError, match=what) as exc:
        MJCFPlant(f, TS, CommandLimits(3.0, 30.0))
    assert exc.value.field == field


def test_emulate_mjcf_bad_input_exits_2(tmp_path, capsys):
    from cartpole_mj.cli import main

    assert main(["emulate", "--port", "0", "--mjcf", str(tmp_path / "missing.xml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cartpole-mj: error: --mjcf") and err.count("\n") == 1
    assert main(["emulate", "--port", "0", "--mjcf-delay-periods", "2"]) == 2
