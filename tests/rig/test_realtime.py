"""Real time over loopback: the emulator is the clock master (separate process) at 500 Hz."""

from __future__ import annotations

import time

import numpy as np

from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope
from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.compose.simulate import RunConfig
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.plant.rig.wire import RIG_WATCHDOG, MeasurementPacket, decode
from cartpole_mj.rig.session import run_session
from tests import warm
from tests.doubles import sigint_default

from .helpers import ProcessEmulator, assert_commands_safe, udp_plant

TS = 0.002  # 500 Hz


def test_realtime_full_scheme_holds_the_stabiliser_with_bounded_latency(tmp_path):
    """What real time can guarantee on a loaded machine: the full scheme (selector included) runs on
    the emulator's clock without a fault, the stabiliser entered at the start holds to the end, and
    the latency statistics are bounded and consistent. (The swing-up's switch time depends on the
    phase of the swing and therefore on scheduling stalls; the lockstep tests pin it exactly.)"""
    config = RunConfig(x0=ExplicitState(0.05, 0.0, -0.1, 0.0), duration=3.0, control_period=TS)
    log = tmp_path / "cmds.bin"
    emu = ProcessEmulator(config.plant_params, TS, log=log, watchdog=0.2)
    # CI has 2 busy cores: tolerate scheduling stalls of up to 100 ms before calling the link stale
    plant = udp_plant(emu.address, config.plant_params, TS, stale_periods=50, keep_sent=True)
    safety = SafetyEnvelope(SafetyConfig.for_plant(config.plant_params, TS, stale_periods=50))
    safety.arm()
    t0 = time.perf_counter()
    result = run_session(config, plant, safety)
    wall = time.perf_counter() - t0
    counters = emu.join(finish=True)
    m = result.metrics
    assert m["safety"]["fault"] is None, m["safety"]
    mode = result.trajectory["mode"]
    assert np.all(mode == MODE_STABILIZE), "the stabiliser must hold once entered"
    assert m["stabilized"] and m["n_switches_to_swingup"] == 0, m
    assert np.max(np.abs(result.trajectory["theta_wrapped"])) < 0.2
    assert wall >= 0.9 * config.duration  # it really ran on the emulator's clock
    rt = m["realtime"]
    n = round(config.duration / TS)
    assert rt["periods"] + rt["skipped_measurements"] + rt["lost"] >= n
    for key in ("p50", "p99", "max"):
        assert 0 < rt["latency_us"][key] < 1e6
    assert rt["latency_us"]["p50"] <= rt["latency_us"]["p99"] <= rt["latency_us"]["max"]
    assert rt["period_jitter_us"]["std"] is not None
    assert 0.0 <= rt["deadline_miss_rate"] <= 1.0
    assert counters is not None and counters["sessions"] == 1 and counters["watchdog_trips"] == 0
    assert_commands_safe(log, config.plant_params, TS, plant.sent)


def test_emulator_watchdog_stops_the_cart_by_itself(tmp_path):
    config = RunConfig(control_period=TS)
    p = config.plant_params
    emu = ProcessEmulator(p, TS, watchdog=0.05, idle_timeout=1.0)
    plant = udp_plant(emu.address, p, TS, stale_periods=50)
    plant.reset(ExplicitState(0.0, 0.0, 0.0, 0.0))
    plant.enable()
    v_bar = 0.0
    for _ in range(40):  # accelerate to 0.4 m/s, then the PC "hangs"
        v_bar = min(0.4, v_bar + 0.5 * p.acceleration_limit * TS)
        meas = plant.step(v_bar, 0.0)
    assert meas.x.x_c_dot > 0.2
    time.sleep(0.3)
    last = None
    while True:  # the measurements kept coming; read what is queued
        try:
            n = plant._sock.recv_into(plant._buf)
        except BlockingIOError:
            break
        pkt = decode(plant._view[:n])
        if isinstance(pkt, MeasurementPacket):
            last = pkt
    assert last is not None and last.flags & RIG_WATCHDOG
    assert abs(last.x.x_c_dot) < 0.01, "the emulator must have stopped the cart"
    plant.close()
    counters = emu.join(finish=True)
    assert counters["watchdog_trips"] == 1


def test_without_enable_the_emulator_does_not_move():
    config = RunConfig(control_period=TS)
    p = config.plant_params
    emu = ProcessEmulator(p, TS, idle_timeout=0.3)
    plant = udp_plant(emu.address, p, TS, stale_periods=50)
    plant.reset(ExplicitState(0.0, 0.0, 0.0, 0.0))
    for _ in range(50):  # never enabled: commands carry no CMD_ENABLE
        meas = plant.step(1.0, 0.0)
    assert abs(meas.x.x_c) < 1e-9 and abs(meas.x.x_c_dot) < 1e-9
    plant.close()
    emu.join(finish=True)


def test_ctrl_c_on_the_rig_command_is_a_controlled_stop(tmp_path):
    import signal
    import subprocess
    import sys

    from cartpole_mj.plant.rig.emulator import read_command_log

    config = RunConfig(control_period=TS)
    p = config.plant_params
    log = tmp_path / "cmds.bin"
    emu = ProcessEmulator(p, TS, log=log, watchdog=0.5)
    proc = warm.Popen([sys.executable, "-m", "cartpole_mj.cli", "rig", "--host", emu.address[0],
                       "--port", str(emu.address[1]), "--arm", "--control-period", str(TS),
                       "--duration", "30", "--stale-periods", "100", "--theta0", "0.3",
                       "--theta-dot0", "-1"],
                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                      preexec_fn=sigint_default)
    def moving() -> bool:  # the swing-up is under way: 500 commands (1 s), one of them > 0.1 m/s
        cmds = read_command_log(log) if log.exists() else np.zeros(0, dtype=[("v_bar", float)])
        return cmds.size > 500 and np.abs(cmds["v_bar"]).max() > 0.1

    try:
        # a condition, not a deadline that sends the signal anyway: a loaded machine takes longer to
        # start the rig (the signal then came before the run and the test failed), never less long
        deadline = time.monotonic() + 120.0
        while not moving():
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "timed out waiting for the swing-up's commands"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    emu.join(finish=True)
    assert proc.returncode == 1, err
    assert "safety stop" in err and "interrupted (Ctrl-C)" in err
    cmds = assert_commands_safe(log, p, TS)
    assert np.max(np.abs(cmds["v_bar"])) > 0.1  # it was moving when interrupted
