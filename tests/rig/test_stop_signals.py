"""SIGTERM, SIGHUP (and SIGINT) stop ``cartpole-mj rig`` and ``cartpole-mj emulate`` the same way.

The rig: a controlled stop whose last command disables, the recording in ``--out`` with the stop
reason, exit 1 and one line. Each test waits on a condition (a command the emulator receives, a HELLO
on a socket), never on a sleep that races; the mid-run signal is sent by the (lockstep, in-process)
emulator itself on a given command, so the rig is stopped at the same period on a quiet or a loaded
machine.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.blocks.safety import STATUS_SAFETY_STOP
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.rig.emulator import RigEmulator, read_command_log
from cartpole_mj.plant.rig.wire import CMD_ENABLE
from tests import warm
from tests.doubles import stop_signals_default
from tests.rig.helpers import assert_commands_safe

TS = 0.001
CLI = [sys.executable, "-m", "cartpole_mj.cli"]


def _start_emulator(log: Path, *extra: str) -> tuple[subprocess.Popen, int]:
    proc = warm.Popen([*CLI, "emulate", "--port", "0", "--lockstep", "--once", "--idle-timeout", "0.5",
                             "--log-commands", str(log), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=stop_signals_default)
    line = proc.stdout.readline()
    assert line.startswith("listening on 127.0.0.1:"), line + proc.stderr.read()
    return proc, int(line.split(":")[1].split()[0])


def _wait_for(condition, what: str, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _finish(proc: subprocess.Popen, timeout: float = 30.0) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


class _SignallingEmulator(RigEmulator):
    """A lockstep emulator (a thread of the test) that sends ``sig`` to the rig process itself, once,
    on the first command after ``MID_RUN`` commands once the swing-up is under way (a command
    |v_bar| > 0.2 m/s received): the signal arrives while the rig waits for the answer to that
    command, at the same period however loaded the machine (no poll of the command log, no run
    going on at full speed until a poll sees it)."""

    def __init__(self, sig: signal.Signals, log: Path) -> None:
        super().__init__(PlantParams(), TS, idle_timeout=0.5, command_log=log)
        self.sig, self.pid, self.sent_at = sig, None, None
        self._moving = False
        self._pid_known = threading.Event()

    def _take_command(self, pkt) -> None:
        super()._take_command(pkt)
        self._moving = self._moving or abs(pkt.v_bar) > 0.2
        if self.sent_at is None and self._moving and self.counters["commands"] > MID_RUN:
            self._pid_known.wait(30.0)
            self.sent_at = self.counters["commands"]
            os.kill(self.pid, self.sig)

    def target(self, pid: int) -> None:
        self.pid = pid
        self._pid_known.set()


MID_RUN = 1000
"""Commands before the mid-run signal (1 s of the run at 1 ms)."""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_signal_mid_run_is_a_controlled_stop_with_the_recording(sig, tmp_path):
    log = tmp_path / "cmds.bin"
    out = tmp_path / "out"
    emu = _SignallingEmulator(sig, log)
    serving = threading.Thread(target=emu.serve, kwargs={"sessions": 1}, daemon=True)
    serving.start()
    rig = warm.Popen([*CLI, "rig", "--host", "127.0.0.1", "--port", str(emu.address[1]), "--arm",
                            "--duration", "600", "--theta0", "0.3", "--theta-dot0", "-1", "--out", str(out)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=stop_signals_default)
    emu.target(rig.pid)
    try:
        _, err = _finish(rig, timeout=120.0)
    finally:
        if rig.poll() is None:
            rig.kill()
        serving.join(10.0)
        emu.stop()
        emu.close()
    assert emu.sent_at is not None, err
    assert rig.returncode == 1, err
    lines = err.strip().splitlines()
    reason = "interrupted (Ctrl-C)" if sig == signal.SIGINT else f"interrupted ({sig.name})"
    assert len(lines) == 1 and lines[0].startswith("cartpole-mj: safety stop at t = "), err
    assert reason in lines[0], err
    cmds = assert_commands_safe(log, PlantParams(), TS)  # the last command disables, v_bar ramped to 0
    assert cmds["flags"][0] & CMD_ENABLE and np.abs(cmds["v_bar"]).max() > 0.2  # it was moving
    m = json.loads((out / "metrics.json").read_text())
    assert m["stop_reason"] == sig.name and m["safety"]["fault"] == reason
    import pyarrow.parquet as pq

    table = pq.read_table(out / "trajectory.parquet")
    assert table.num_rows > 900
    status = table.column("status").to_numpy().astype(int)
    stop = (status[:-1] & STATUS_SAFETY_STOP) != 0
    assert stop.any() and stop[np.argmax(stop):].all()  # the recording ends with the stop ramp
    assert not list(out.glob(".*tmp"))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_a_stop_signal_during_the_handshake_sends_nothing_and_writes_nothing(sig, tmp_path):
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a "rig" that never answers
    silent.bind(("127.0.0.1", 0))
    silent.settimeout(60.0)
    out = tmp_path / "out"
    rig = warm.Popen([*CLI, "rig", "--host", "127.0.0.1", "--port", str(silent.getsockname()[1]),
                            "--arm", "--duration", "5", "--connect-timeout", "60", "--out", str(out)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=stop_signals_default)
    try:
        silent.recvfrom(2048)  # the first HELLO: the rig is in the handshake
        rig.send_signal(sig)
        _, err = _finish(rig)
    finally:
        silent.close()
        if rig.poll() is None:
            rig.kill()
    assert rig.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"interrupted ({sig.name}) before the run started" in lines[0], err
    assert not out.exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_emulate_ends_on_a_stop_signal_with_one_line(sig, tmp_path):
    log = tmp_path / "cmds.bin"
    emu, _ = _start_emulator(log)
    emu.send_signal(sig)
    _, err = _finish(emu)
    assert emu.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    reason = "interrupted (Ctrl-C)" if sig == signal.SIGINT else f"interrupted ({sig.name})"
    assert len(lines) == 1 and lines[0].startswith(f"cartpole-mj: emulate: {reason}"), err
    assert read_command_log(log).size == 0 and log.stat().st_size == 0


@pytest.mark.parametrize("delay", [0.15, 0.3, 0.45])
def test_a_stop_signal_at_any_moment_leaves_consistent_records(delay):
    """SIGTERM from a timer thread at an arbitrary moment of a lockstep session (in process): the
    stop is controlled and every record is whole (the signal is taken where nothing is half-done)."""
    import os
    import threading

    from cartpole_mj.compose.simulate import RunConfig
    from cartpole_mj.core.coords import ExplicitState
    from cartpole_mj.core.stopsignals import deferred, stop_signals
    from cartpole_mj.plant.rig.udp_plant import UDPPlant
    from cartpole_mj.rig.session import default_safety, run_session
    from tests.rig.helpers import ThreadEmulator, limits_of

    config = RunConfig(duration=30.0, mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0))
    emu = ThreadEmulator(config.plant_params, TS)
    timer = threading.Timer(delay, os.kill, (os.getpid(), signal.SIGTERM))

    class Plant(UDPPlant):
        def reset(self, x0):  # the clock starts once the session runs
            meas = super().reset(x0)
            timer.start()
            return meas

    p = config.plant_params
    plant = Plant(*emu.address, TS, limits_of(p), keep_sent=True)
    safety = default_safety(config)
    safety.arm()
    with stop_signals(), deferred():
        try:
            result = run_session(config, plant, safety)
        finally:
            timer.cancel()
            emu.join(finish=True)
    assert result.metrics["stop_reason"] == "SIGTERM", result.metrics["safety"]
    s = plant.stats
    assert len(s.recv_ns) == len(s.spans) == len(s.rig_t) and len(s.latency_ns) >= len(s.recv_ns) - 1
    assert len(result.trajectory) == len(result.trajectory["x_c"]) > 10
    assert plant.sent[-1][3] & CMD_ENABLE == 0 and plant.sent[-1][1] == 0.0  # the last command disables


def test_a_recording_that_fails_mid_run_ends_in_a_stop_and_one_line(tmp_path, monkeypatch, capsys):
    """The --out writer fails (a full disk) in the middle of the run: the loop stops under control,
    the emulator's last command disables, nothing half-written is left, one line, exit 1."""
    from cartpole_mj.cli import main
    from cartpole_mj.simulation.trajectory import ParquetTrajectoryWriter
    from tests.rig.helpers import ThreadEmulator

    def full_disk(self, block):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ParquetTrajectoryWriter, "__call__", full_disk)
    log = tmp_path / "cmds.bin"
    p = PlantParams()
    emu = ThreadEmulator(p, TS, command_log=log)
    out = tmp_path / "out"
    code = main(["rig", "--host", emu.address[0], "--port", str(emu.address[1]), "--arm", "--duration", "10",
                 "--mode", "stabilizer", "--theta0", "0.05", "--theta-dot0", "0.5", "--out", str(out)])
    emu.join(finish=True)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert "safety stop" in err[0] and "loop raised OSError" in err[0] and "nothing written" in err[0]
    assert_commands_safe(log, p, TS)  # ramped down, the last command disables
    assert not out.exists() or not any(out.iterdir())
