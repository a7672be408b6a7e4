"""Lockstep emulator over loopback = the direct MuJoCo run: same controller code, same numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cartpole_mj.blocks.safety import STATUS_SAFETY_STOP, PlantFault, SafetyError
from cartpole_mj.compose.simulate import RunConfig, simulate
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.reference import parse_schedule
from cartpole_mj.rig.session import default_safety, run_session

from .helpers import ThreadEmulator, assert_commands_safe, udp_plant


def _over_emulator(config: RunConfig, tmp_path):
    log = tmp_path / "commands.bin"
    emu = ThreadEmulator(config.plant_params, config.control_period, command_log=log)
    safety = default_safety(config)
    safety.arm()
    result = run_session(config, udp_plant(emu.address, config.plant_params, config.control_period), safety)
    counters = emu.join(finish=True)
    return result, counters, log


def test_default_run_is_reproduced_exactly(tmp_path):
    config = RunConfig()  # the thesis's full explicit scheme, 30 s from hanging
    direct = simulate(config)
    result, counters, log = _over_emulator(config, tmp_path)
    assert result.metrics["safety"]["fault"] is None
    assert len(result.trajectory) == len(direct.trajectory)
    for name, col in direct.trajectory.columns.items():
        assert np.array_equal(col, result.trajectory[name], equal_nan=True), name
    for key in ("switch_time", "stabilized", "final_state", "max_abs_x_c", "max_abs_force"):
        assert result.metrics[key] == direct.metrics[key]
    rt = result.metrics["realtime"]
    assert rt["periods"] == round(config.duration / config.control_period)
    assert rt["lost"] == rt["corrupted"] == rt["duplicated"] == rt["out_of_order"] == 0
    assert counters["sessions"] == 1
    assert_commands_safe(log, config.plant_params, config.control_period)


def test_stabilizer_with_reference_steps_is_reproduced_exactly(tmp_path):
    config = RunConfig(mode="stabilizer", stabilizer="lqr", x0=ExplicitState(0.1, 0.0, 0.0, 0.0),
                       duration=4.0, control_period=0.002, x_ref=parse_schedule("0:0.3,2:-0.2"))
    direct = simulate(config)
    result, _, log = _over_emulator(config, tmp_path)
    n = round(config.duration / config.control_period)
    for name in ("theta", "x_c", "v_bar", "force", "mode", "x_c_ref"):
        assert np.array_equal(direct.trajectory[name][:n], result.trajectory[name][:n]), name
    # the cart still moves at the end (x_c* = -0.2 was set at 2 s): the rig run ends with a ramp to 0
    ramp = result.trajectory["v_bar"][n:-1]
    step = config.plant_params.acceleration_limit * config.control_period
    assert abs(direct.trajectory["v_bar"][n - 1]) > step
    assert ramp.size > 0 and ramp[-1] == 0.0
    assert np.all((result.trajectory["status"][n:-1].astype(int) & STATUS_SAFETY_STOP) != 0)
    assert result.metrics["safety"]["fault"] is None
    assert_commands_safe(log, config.plant_params, config.control_period)


def test_no_motion_without_the_arm_step(tmp_path):
    config = RunConfig(duration=0.1)
    emu = ThreadEmulator(config.plant_params, config.control_period, idle_timeout=0.1)
    with pytest.raises(SafetyError, match="not armed"):
        run_session(config, udp_plant(emu.address, config.plant_params, config.control_period),
                    default_safety(config))
    assert emu.join(stop=True)["sessions"] == 0  # nothing was sent, not even a HELLO


def test_rejected_control_period_is_a_clear_error(tmp_path):
    config = RunConfig(duration=0.1, control_period=0.002)
    emu = ThreadEmulator(config.plant_params, 0.001, idle_timeout=0.1)
    safety = default_safety(config)
    safety.arm()
    with pytest.raises(PlantFault, match="control period not supported"):
        run_session(config, udp_plant(emu.address, config.plant_params, 0.002), safety)
    emu.join(stop=True)


def test_x0_is_sent_to_the_emulator(tmp_path):
    x0 = ExplicitState(math.pi / 9, 0.2, 0.0, 0.1)
    config = RunConfig(mode="stabilizer", x0=x0, duration=0.01)
    result, _, _ = _over_emulator(config, tmp_path)
    first = result.trajectory
    assert (first["theta"][0], first["x_c"][0], first["theta_dot"][0], first["x_c_dot"][0]) == tuple(x0)


def test_emulator_enforces_its_own_limits_whatever_arrives():
    from cartpole_mj.plant.rig.wire import RIG_FAULT

    config = RunConfig(control_period=0.001)
    p = config.plant_params
    emu = ThreadEmulator(p, 0.001, idle_timeout=0.2)
    plant = udp_plant(emu.address, p, 0.001)
    plant.reset(ExplicitState(0.0, 0.0, 0.0, 0.0))
    plant.enable()
    step = p.acceleration_limit * 0.001
    for k in range(1, 200):  # a PC without a safety envelope asking for 10 m/s at once
        meas = plant.step(10.0, 0.0)
        assert meas.x.x_c_dot <= min(k * step, p.velocity_limit) + 1e-9
    assert meas.x.x_c_dot > 0.5 * min(199 * step, p.velocity_limit)
    with pytest.raises(PlantFault, match="fault"):
        plant.step(math.nan, 0.0)  # a non-finite command latches RIG_FAULT: the rig stops itself
    assert plant.rig_flags & RIG_FAULT
    plant.close()
    emu.join(finish=True)


def test_emulator_survives_garbage_then_serves_a_session(tmp_path):
    import socket

    from cartpole_mj.plant.rig import wire

    config = RunConfig(mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0), duration=0.2)
    emu = ThreadEmulator(config.plant_params, config.control_period)
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    hello = wire.encode_hello(1, config.control_period, config.x0)
    for data in (b"", b"\x00" * 56, hello[:-1], hello[:-4] + b"\0\0\0\0", b"CP" + bytes(62),
                 wire.encode_command(0, 1.0, 0.0, wire.CMD_ENABLE)):  # a stray command: no session
        junk.sendto(data, emu.address)
    junk.close()
    safety = default_safety(config)
    safety.arm()
    result = run_session(config, udp_plant(emu.address, config.plant_params, config.control_period), safety)
    counters = emu.join(finish=True)
    assert result.metrics["safety"]["fault"] is None and counters["sessions"] == 1
    assert counters["corrupted"] == 5


def test_a_second_pc_is_rejected_while_a_session_runs():
    import socket

    from cartpole_mj.plant.rig.wire import Ack, decode, encode_hello

    config = RunConfig(mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0), duration=0.05)
    emu = ThreadEmulator(config.plant_params, config.control_period, idle_timeout=0.5)
    first = udp_plant(emu.address, config.plant_params, config.control_period)
    first.reset(config.x0)  # session of the first PC, now idle
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.settimeout(2.0)
    other.sendto(encode_hello(9, config.control_period, config.x0), emu.address)
    ack = decode(other.recv(100))
    other.close()
    first.close()
    emu.join(finish=True)
    assert isinstance(ack, Ack) and not ack.accepted and ack.reason == "busy"


def test_a_busy_rig_is_asked_again_until_its_previous_session_ends():
    """A rig still serving the previous session (a calibration's next excitation, a quick re-run)
    answers "busy": the PC asks again until its connect timeout, then says so."""
    import threading

    from cartpole_mj.plant.rig.emulator import RigEmulator

    config = RunConfig(mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0), duration=0.05)
    emu = RigEmulator(config.plant_params, config.control_period, idle_timeout=30.0)
    serving = threading.Thread(target=emu.serve, kwargs={"sessions": 2}, daemon=True)
    serving.start()
    first = udp_plant(emu.address, config.plant_params, config.control_period)
    first.reset(config.x0)  # the previous session, idle: the rig keeps it for 30 s
    ended = threading.Event()
    try:
        late = udp_plant(emu.address, config.plant_params, config.control_period, connect_timeout=0.3)
        with pytest.raises(PlantFault, match=r"rejected the session: busy .* for 0.3 s"):
            late.reset(config.x0)
        late.close()
        waiting = udp_plant(emu.address, config.plant_params, config.control_period, connect_timeout=30.0)
        before = emu.counters["rejected"]

        def end_first_once_asked() -> None:  # the previous session ends while the next one asks
            while emu.counters["rejected"] < before + 2 and not ended.is_set():
                ended.wait(0.01)
            emu.idle_timeout = 0.0  # the rig ends the idle session now

        closer = threading.Thread(target=end_first_once_asked, daemon=True)
        closer.start()
        m = waiting.reset(config.x0)  # busy first, then accepted
        assert math.isfinite(m.t) and emu.counters["rejected"] >= before + 2
        waiting.close()
    finally:
        ended.set()
        first.close()
        emu.stop()
        serving.join(5.0)
        emu.close()
