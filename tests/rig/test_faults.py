"""Fault injection over loopback (real-time emulator in its own process, 500 Hz).

Every case ends either normally (faults the link absorbs: duplicates, reordering) or in a controlled
stop whose message names the cause; in all cases every command the emulator received is finite,
within the velocity limit, changes by at most ``acceleration * Ts`` and the last one disables.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import Selector
from cartpole_mj.compose.simulate import RunConfig
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import SelectorThresholds
from cartpole_mj.core.reference import Schedule
from cartpole_mj.plant.rig.emulator import FaultConfig
from cartpole_mj.rig.session import run_session
from cartpole_mj.simulation.loop import run_loop
from tests.doubles import Push, Raises

from .helpers import ProcessEmulator, ThreadEmulator, assert_commands_safe, limits_of, udp_plant

TS = 0.002
UPRIGHT = ExplicitState(0.05, 0.0, 0.0, 0.0)


def _run(tmp_path, faults=None, duration=1.5, stale=100, kill_after=None, law=None):
    """One run at 500 Hz against a forked real-time emulator. ``stale`` defaults to 100 periods
    (0.2 s): CI has 2 busy cores, and a scheduling stall must not pre-empt the fault under test."""
    config = RunConfig(mode="stabilizer", x0=UPRIGHT, duration=duration, control_period=TS)
    p = config.plant_params
    log = tmp_path / "cmds.bin"
    emu = ProcessEmulator(p, TS, log=log, faults=faults, watchdog=0.2)
    plant = udp_plant(emu.address, p, TS, stale_periods=stale, keep_sent=True)
    safety = SafetyEnvelope(SafetyConfig.for_plant(p, TS, stale_periods=stale))
    safety.arm()
    if kill_after is not None:  # kill_after seconds into the session (not counting a slow handshake)
        def kill_mid_run() -> None:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and not (log.exists() and log.stat().st_size > 0):
                time.sleep(0.005)
            time.sleep(kill_after)
            emu.kill()

        threading.Thread(target=kill_mid_run, daemon=True).start()
    if law is None:
        result = run_session(config, plant, safety)
        stats = result.metrics["realtime"]
        cols = result.trajectory.columns
    else:
        scheme = ControlScheme(law, law, Selector(SelectorThresholds()), TS, limits_of(p), p.l, "stabilizer")
        cols = run_loop(plant, scheme, UPRIGHT, duration, Schedule(), safety=safety).columns()
        plant.close()
        stats = plant.stats.summary()
    emu.join(finish=True)
    cmds = assert_commands_safe(log, p, TS, plant.sent)
    return safety, stats, cols, cmds, p


@pytest.mark.parametrize(("kind", "rate"), [("drop", 0.5), ("corrupt", 0.5)])
def test_heavy_loss_or_corruption_ends_in_a_controlled_stop(tmp_path, kind, rate):
    # 5 periods = 10 ms without a new measurement: 50 % loss makes such gaps certain within 1.5 s
    safety, stats, _, _, _ = _run(tmp_path, FaultConfig(direction="measurements", seed=3, **{kind: rate}),
                                  stale=5)
    assert safety.fault is not None and safety.fault.startswith("stale measurement"), safety.fault
    assert stats["lost" if kind == "drop" else "corrupted"] > 0


@pytest.mark.parametrize(("kind", "rate", "counter"), [("duplicate", 0.5, "duplicated"),
                                                       ("reorder", 0.5, "out_of_order")])
def test_duplicates_and_reordering_are_absorbed(tmp_path, kind, rate, counter):
    safety, stats, cols, _, _ = _run(tmp_path, FaultConfig(direction="measurements", seed=1, **{kind: rate}),
                                     stale=100)
    assert safety.fault is None, safety.fault
    assert stats[counter] > 0.2 * stats["periods"]
    assert abs(cols["theta"][-1]) < 0.05  # still balancing


@pytest.mark.parametrize("rate", [0.1, 0.3])
def test_faults_in_both_directions_never_send_a_bad_command(tmp_path, rate):
    faults = FaultConfig(drop=rate, duplicate=rate, reorder=rate, corrupt=rate, direction="both", seed=7)
    safety, stats, _, _, _ = _run(tmp_path, faults, stale=5)
    assert stats["lost"] + stats["corrupted"] + stats["duplicated"] + stats["out_of_order"] > 0
    if safety.fault is not None:
        assert safety.fault.startswith(("stale measurement", "the rig reports")), safety.fault


def _lockstep_run(tmp_path, faults):
    """One stabiliser run against a lockstep emulator (a thread): it answers each command, so a
    faulty measurement cannot be skipped (in real time a late loop uses the newest queued
    measurement and counts the older ones as skipped, by design; one late period at sequence 200 then
    hid the fault and the tests flaked). The safety envelope, the trajectory's columns, the command
    log's check."""
    config = RunConfig(mode="stabilizer", x0=UPRIGHT, duration=1.5, control_period=TS)
    p = config.plant_params
    log = tmp_path / "cmds.bin"
    emu = ThreadEmulator(p, TS, faults=faults, command_log=log)
    plant = udp_plant(emu.address, p, TS, keep_sent=True)
    safety = SafetyEnvelope(SafetyConfig.for_plant(p, TS))
    safety.arm()
    cols = run_session(config, plant, safety).trajectory.columns
    emu.join(finish=True)
    assert_commands_safe(log, p, TS, plant.sent)
    return safety, cols


def test_nan_in_a_measurement(tmp_path):
    safety, cols = _lockstep_run(tmp_path, FaultConfig(nan_at=200))
    assert safety.fault == "non-finite measurement: theta = nan"
    assert np.isnan(cols["theta"]).any()


def test_implausible_jump(tmp_path):
    safety, _ = _lockstep_run(tmp_path, FaultConfig(jump_at=200))
    assert safety.fault is not None
    assert safety.fault.startswith("implausible measurement jump: x_c moved +0.3"), safety.fault


def test_silent_rig(tmp_path):
    safety, _, _, _, _ = _run(tmp_path, FaultConfig(silent_after=300))
    assert safety.fault.startswith("stale measurement: no packet from the rig"), safety.fault


def test_emulator_killed_mid_run(tmp_path):
    safety, _, _, _, _ = _run(tmp_path, duration=3.0, kill_after=1.0)
    assert safety.fault is not None
    assert "unreachable" in safety.fault or "stale measurement" in safety.fault, safety.fault
    assert safety.t_fault < 2.5


def test_cart_driven_toward_the_track_end(tmp_path):
    safety, _, cols, _, p = _run(tmp_path, duration=4.0, law=Push())
    assert safety.fault.startswith("soft track limit"), safety.fault
    assert np.nanmax(cols["x_c"]) < p.track_half_length
    assert abs(cols["x_c_dot"][-1]) < 0.05


def test_controller_raising(tmp_path):
    safety, _, _, cmds, _ = _run(tmp_path, duration=2.0, law=Raises(RuntimeError, "controller bug", 3.0))
    assert safety.fault == "controller raised RuntimeError: controller bug"
    assert np.max(np.abs(cmds["v_bar"])) > 0.1  # it was moving when the law failed
