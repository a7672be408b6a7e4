"""The emulator refuses what a rig must refuse, and never streams a reset plant as a normal one."""

from __future__ import annotations

import math
import os
import socket

import numpy as np
import pytest

from cartpole_mj.blocks.safety import PlantFault
from cartpole_mj.cli import main
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.plant.rig import wire
from cartpole_mj.plant.rig.emulator import FaultConfig, RigEmulator, resolve_peer
from tests.rig.helpers import ThreadEmulator, udp_plant

TS = 0.001
HANG = ExplicitState(math.pi, 0.0, 0.0, 0.0)


def _client(timeout: float = 2.0) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(timeout)
    return sock


def _hello(emu: ThreadEmulator, period: float, x0: ExplicitState, sock: socket.socket | None = None):
    own = sock is None
    sock = sock or _client()
    try:
        sock.sendto(wire.encode_hello(5, period, x0), emu.address)
        return wire.decode(sock.recv(100))
    finally:
        if own:
            sock.close()


@pytest.mark.parametrize(("period", "x0", "reason"), [
    (math.nan, HANG, "control period not supported"),
    (math.inf, HANG, "control period not supported"),
    (0.002, HANG, "control period not supported"),
    (TS, HANG._replace(theta=1e300), "x0.theta out of range"),
    (TS, HANG._replace(theta_dot=1e6), "x0.theta_dot out of range"),
    (TS, HANG._replace(x_c=5.0), "x0.x_c outside the track"),
    (TS, HANG._replace(x_c=-1.001), "x0.x_c outside the track"),
    (TS, HANG._replace(x_c_dot=50.0), "x0.x_c_dot above the velocity limit"),
    (TS, HANG._replace(theta=math.nan), "initial state not finite"),
])
def test_a_bad_hello_gets_a_nack_naming_the_field(period: float, x0: ExplicitState, reason: str) -> None:
    emu = ThreadEmulator(PlantParams(), TS, idle_timeout=0.2)
    ack = _hello(emu, period, x0)
    counters = emu.join(stop=True)
    assert isinstance(ack, wire.Ack) and not ack.accepted and ack.reason == reason
    assert counters["sessions"] == 0 and counters["measurements_sent"] == 0


def test_the_edge_of_the_range_is_accepted() -> None:
    emu = ThreadEmulator(PlantParams(), TS, idle_timeout=0.2)
    ack = _hello(emu, TS, ExplicitState(100.0, 1.0, -100.0, 0.5))
    emu.join(finish=True)
    assert isinstance(ack, wire.Ack) and ack.accepted


def test_only_the_configured_peer_gets_the_session() -> None:
    mine, other = _client(), _client()
    try:
        emu = ThreadEmulator(PlantParams(), TS, idle_timeout=0.3, peer=mine.getsockname())
        ack = _hello(emu, TS, HANG, other)  # a third host is first: refused
        assert not ack.accepted and ack.reason == "not the configured peer"
        ack = _hello(emu, TS, HANG, mine)
        assert ack.accepted
        counters = emu.join(finish=True)
    finally:
        mine.close()
        other.close()
    assert counters["sessions"] == 1 and counters["rejected"] == 1


def test_default_peer_is_loopback_only() -> None:
    emu = RigEmulator(PlantParams(), TS)
    try:
        assert emu.accepts_peer(("127.0.0.1", 4000)) and emu.accepts_peer(("127.3.2.1", 1))
        assert not emu.accepts_peer(("192.0.2.7", 4000)) and not emu.accepts_peer(("10.0.0.1", 1))
    finally:
        emu.close()
    emu = RigEmulator(PlantParams(), TS, peer="192.0.2.7")
    try:
        assert emu.accepts_peer(("192.0.2.7", 1234)) and not emu.accepts_peer(("127.0.0.1", 1234))
    finally:
        emu.close()


@pytest.mark.parametrize(("text", "expected"), [("192.0.2.7", ("192.0.2.7", None)),
                                                ("192.0.2.7:9000", ("192.0.2.7", 9000)),
                                                ("localhost:5", ("127.0.0.1", 5))])
def test_peer_parsing(text: str, expected: tuple) -> None:
    assert resolve_peer(text) == expected


@pytest.mark.parametrize("text", ["", ":5", "192.0.2.7:0", "192.0.2.7:x", "no-such-host.invalid"])
def test_bad_peer_is_a_parameter_error(text: str) -> None:
    with pytest.raises(ParameterError, match="peer"):
        resolve_peer(text)


def test_an_unstable_plant_is_a_latched_fault_with_no_state() -> None:
    # MuJoCo diverges at the first step and resets the state to zero
    params = PlantParams(m_c=0.001, m_p=0.001, kv=1e7, timestep=0.01, force_limit=1e5)
    period = 0.01
    emu = ThreadEmulator(params, period, idle_timeout=0.3)
    sock = _client()
    try:
        ack = _hello(emu, period, HANG._replace(theta_dot=1.0), sock)
        assert ack.accepted
        meas = [wire.decode(sock.recv(100))]  # measurement 0: the reset state
        for _ in range(20):
            sock.sendto(wire.encode_command(meas[-1].seq, 0.5, 0.0, wire.CMD_ENABLE), emu.address)
            meas.append(wire.decode(sock.recv(100)))
    finally:
        sock.close()
    counters = emu.join(finish=True)
    assert counters["plant_faults"] == 1
    faulted = [m for m in meas if m.flags & wire.RIG_FAULT]
    assert faulted, "the instability must reach the PC"
    first = meas.index(faulted[0])
    for m in meas[first:]:  # latched; never a number from the reset plant, never 'enabled'
        assert m.flags & wire.RIG_FAULT and not m.flags & wire.RIG_ENABLED
        assert all(math.isnan(c) for c in m.x)
    for m in meas[:first]:
        assert all(math.isfinite(c) for c in m.x)


def test_the_pc_stops_on_the_unstable_plant() -> None:
    from cartpole_mj.compose.simulate import RunConfig
    from cartpole_mj.rig.session import default_safety, run_session

    params = PlantParams(m_c=0.001, m_p=0.001, kv=1e7, timestep=0.01, force_limit=1e5)
    config = RunConfig(plant_params=params, control_period=0.01, duration=0.5, mode="stabilizer",
                       x0=ExplicitState(0.1, 0.0, 0.0, 0.0))
    emu = ThreadEmulator(params, 0.01, idle_timeout=0.3)
    safety = default_safety(config)
    safety.arm()
    result = run_session(config, udp_plant(emu.address, params, 0.01), safety)
    emu.join(finish=True)
    fault = result.metrics["safety"]["fault"]
    assert fault is not None  # a diverging plant is a controlled stop, whichever check sees it first
    x_c = result.trajectory["x_c"]
    assert not any((x_c[1:] == 0.0) & (result.trajectory["theta"][1:] == 0.0))  # no reset-plant row


def test_lockstep_refuses_lossy_faults() -> None:
    for kind in ("drop", "reorder", "corrupt"):
        with pytest.raises(ParameterError, match="real-time"):
            RigEmulator(PlantParams(), TS, faults=FaultConfig(**{kind: 0.1}))
    RigEmulator(PlantParams(), TS, faults=FaultConfig(duplicate=0.1)).close()  # harmless in lockstep
    RigEmulator(PlantParams(), TS, realtime=True, faults=FaultConfig(drop=0.1)).close()


@pytest.mark.parametrize(("args", "option"), [
    (["--drop", "0.1"], "--drop"),
    (["--reorder", "0.1", "--lockstep"], "--reorder"),
    (["--host", ""], "--host"),
    (["--host", "  "], "--host"),
    (["--peer", "no-such-host.invalid"], "--peer"),
    (["--peer", "127.0.0.1:99999"], "--peer"),
])
def test_emulate_cli_refuses_with_one_line(args: list[str], option: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--port", "0", "--once", *args]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"cartpole-mj: error: {option}"), captured.err
    assert "listening" not in captured.out


def test_lockstep_stale_stop_quotes_the_timeout_it_waited() -> None:
    config_params = PlantParams()
    emu = ThreadEmulator(config_params, TS, idle_timeout=0.5, faults=FaultConfig(silent_after=3))
    plant = udp_plant(emu.address, config_params, TS, stale_periods=5, connect_timeout=0.2)
    try:
        plant.reset(HANG)
        plant.enable()
        with pytest.raises(PlantFault) as info:
            for _ in range(10):
                plant.step(0.0, 0.0)
    finally:
        plant.close()
        emu.join(finish=True)
    msg = str(info.value)
    assert "200 ms" in msg and "connect timeout" in msg and "periods" not in msg, msg


def test_rig_session_streams_its_rows_to_the_file(tmp_path) -> None:
    """Lockstep is deterministic: the streamed rig file holds the rows of the same session kept in
    memory, and the metrics match."""
    from cartpole_mj.compose.simulate import RunConfig
    from cartpole_mj.rig.session import default_safety, run_session
    from cartpole_mj.simulation.trajectory import ParquetTrajectoryWriter, Recorder, Trajectory

    config = RunConfig(duration=2.0, mode="stabilizer", x0=ExplicitState(0.1, 0.0, 0.0, 0.0))

    def session(recorder=None):
        emu = ThreadEmulator(config.plant_params, config.control_period)
        safety = default_safety(config)
        safety.arm()
        result = run_session(config, udp_plant(emu.address, config.plant_params, config.control_period),
                             safety, recorder=recorder)
        emu.join(finish=True)
        return result

    kept = session()
    writer = ParquetTrajectoryWriter(tmp_path / "rig" / "trajectory.parquet")
    result = session(Recorder(chunk=256, sink=writer, keep=False))
    assert len(result.trajectory.columns) == 0 and "realtime" in result.metrics
    streamed = Trajectory.load(tmp_path / "rig" / "trajectory.parquet")
    assert list(streamed.columns) == list(kept.trajectory.columns)
    for k, col in kept.trajectory.columns.items():
        assert np.array_equal(streamed[k], col, equal_nan=True), k
    assert streamed.meta["metrics"]["realtime"] == result.metrics["realtime"]
    for key in ("switch_time", "stabilized", "final_state", "max_abs_x_c", "events", "safety",
                "end_stop_contacts", "end_stop_time"):
        assert result.metrics[key] == kept.metrics[key], key


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_end_stop_is_a_latched_rig_fault(direction: float) -> None:
    """The cart driven into the emulator's own track end (0.25 m): RIG_FAULT latched at the stop,
    commands no longer followed (the emulator brakes by itself), measurements still finite."""
    params = PlantParams(track_half_length=0.25)
    emu = ThreadEmulator(params, TS, idle_timeout=0.3)
    sock = _client()
    try:
        assert _hello(emu, TS, ExplicitState(0.0, 0.2 * direction, 0.0, 0.0), sock).accepted
        meas = [wire.decode(sock.recv(100))]
        for _ in range(400):  # 0.5 m/s towards the stop: it is 5 cm away
            sock.sendto(wire.encode_command(meas[-1].seq, 0.5 * direction, 0.0, wire.CMD_ENABLE),
                        emu.address)
            meas.append(wire.decode(sock.recv(100)))
    finally:
        sock.close()
    counters = emu.join(finish=True)
    assert counters["end_stops"] == 1 and emu.emu.fault.startswith("end stop: x_c = ")
    x = np.array([m.x.x_c for m in meas])
    faulted = np.array([bool(m.flags & wire.RIG_FAULT) for m in meas])
    first = int(np.argmax(faulted))
    assert faulted[first:].all() and not faulted[:first].any()
    assert abs(x[first]) >= 0.25 > abs(x[first - 1])  # at the stop, not before it
    assert not any(m.flags & wire.RIG_ENABLED for m in meas[first:])
    assert np.isfinite(x).all() and abs(meas[-1].x.x_c_dot) < 1e-3  # stopped, real numbers
    assert np.abs(x).max() < 0.25 + 0.03


def test_the_rig_session_stops_at_the_emulators_end_stop() -> None:
    """The PC believes in a 1-m track, the emulator's is 0.25 m: the session ends in a controlled stop
    on the rig's fault report, not at 0.258 m with no fault (issue 21, item 5)."""
    from cartpole_mj.compose.simulate import RunConfig
    from cartpole_mj.rig.session import default_safety, run_session

    config = RunConfig(duration=10.0)
    emu = ThreadEmulator(PlantParams(track_half_length=0.25), TS, idle_timeout=0.3)
    safety = default_safety(config)
    safety.arm()
    result = run_session(config, udp_plant(emu.address, config.plant_params, TS), safety)
    counters = emu.join(finish=True)
    assert counters["end_stops"] == 1
    assert "the rig reports fault" in result.metrics["safety"]["fault"]
    assert result.metrics["stop_reason"] == result.metrics["safety"]["fault"]
    assert np.nanmax(np.abs(result.trajectory["x_c"])) < 0.25 + 0.03


def test_a_command_log_that_cannot_be_opened_is_refused_with_one_line(tmp_path, capsys) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # no reader: opening it for writing would block forever
    blocker = tmp_path / "file"
    blocker.write_text("")
    for path in (fifo, blocker / "cmds.bin", tmp_path):
        assert main(["emulate", "--port", "0", "--once", "--log-commands", str(path)]) == 2
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("cartpole-mj: error: --log-commands") \
            and str(path) in lines[0], captured.err
        assert "listening" not in captured.out
    with pytest.raises(ParameterError, match="command_log: cannot open"):
        RigEmulator(PlantParams(), TS, command_log=fifo)


def test_a_full_disk_ends_the_command_log_not_the_session() -> None:
    """/dev/full: every write fails with ENOSPC. The emulator warns once and serves the session to the
    end; the commands it could not log are counted."""
    from cartpole_mj.compose.simulate import RunConfig
    from cartpole_mj.rig.session import default_safety, run_session

    if not os.path.exists("/dev/full"):
        pytest.skip("needs /dev/full (Linux)")
    config = RunConfig(duration=0.3, mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0))
    warned: list[str] = []
    emu = ThreadEmulator(config.plant_params, TS, command_log="/dev/full", warn=warned.append)
    safety = default_safety(config)
    safety.arm()
    result = run_session(config, udp_plant(emu.address, config.plant_params, TS), safety)
    counters = emu.join(finish=True)
    assert result.metrics["safety"]["fault"] is None  # the session went to the end
    assert len(warned) == 1 and "/dev/full" in warned[0] and "No space left" in warned[0]
    assert counters["unlogged_commands"] == counters["commands"] >= 300


def test_a_short_write_never_leaves_a_torn_record(tmp_path, monkeypatch) -> None:
    """The disk fills in the middle of a record: the partial record is cut off, the log stays aligned."""
    from cartpole_mj.plant.rig import emulator as emulator_module
    from cartpole_mj.plant.rig.emulator import read_command_log

    log = tmp_path / "cmds.bin"
    emu = RigEmulator(PlantParams(), TS, command_log=log, warn=lambda m: None)
    real_write = os.write
    calls = []

    def write(fd, data):
        calls.append(len(data))
        return real_write(fd, data if len(calls) < 3 else data[:13])  # the 3rd record: 13 of 32 bytes

    monkeypatch.setattr(emulator_module.os, "write", write)
    for seq in range(5):
        emu._take_command(wire.CommandPacket(seq, 0.1, 0.0, 0))
    emu.close()
    assert log.stat().st_size == 2 * 32 and read_command_log(log)["seq"].tolist() == [0, 1]
    assert emu.log_error is not None and emu.counters["unlogged_commands"] == 3


@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_finish_takes_the_queued_commands_then_ends_the_session_without_the_idle_wait(
        tmp_path, realtime: bool) -> None:
    """``finish`` (the PC is done): the commands already queued, the final disabling ones among them,
    are taken and logged, and the session ends at once, not after ``idle_timeout`` (here an hour:
    the thread's join bound is liveness only). Without a session, ``serve`` returns at once too."""
    import threading

    from cartpole_mj.plant.rig.emulator import read_command_log

    log = tmp_path / "cmds.bin"
    emu = RigEmulator(PlantParams(), TS, idle_timeout=3600.0, realtime=realtime, command_log=log)
    serving = threading.Thread(target=emu.serve, kwargs={"sessions": 1}, daemon=True)
    serving.start()
    plant = udp_plant(emu.address, PlantParams(), TS, stale_periods=1000)
    try:
        plant.reset(HANG)
        plant.enable()
        for _ in range(20):
            plant.step(0.1, 0.0)
    finally:
        plant.close()  # sends the disabling commands: queued at the emulator when send returns
    emu.finish()
    serving.join(60.0)
    alive = serving.is_alive()
    emu.stop()
    serving.join(5.0)
    emu.close()
    assert not alive, "finish must end the session without waiting for the idle timeout"
    cmds = read_command_log(log)
    assert emu.counters["sessions"] == 1 and emu.counters["commands"] == cmds.size >= 21
    assert cmds["flags"][-1] & wire.CMD_ENABLE == 0 and cmds["v_bar"][-1] == 0.0  # the disable, taken
    idle = RigEmulator(PlantParams(), TS, idle_timeout=3600.0, realtime=realtime)
    idle.finish()
    idle.serve()  # no session, nothing queued: returns (a hang here fails the suite's timeout)
    idle.close()
    assert idle.counters["sessions"] == 0
