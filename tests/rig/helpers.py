"""Test helpers: emulators on 127.0.0.1 ephemeral ports (lockstep: a thread; real time: a forked process)."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
from pathlib import Path

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.rig.emulator import FaultConfig, RigEmulator, read_command_log
from cartpole_mj.plant.rig.udp_plant import UDPPlant
from cartpole_mj.plant.rig.wire import CMD_ENABLE


def limits_of(p: PlantParams) -> CommandLimits:
    return CommandLimits(p.velocity_limit, p.acceleration_limit)


class ThreadEmulator:
    """A lockstep (or real-time) emulator served by a thread of this process."""

    def __init__(self, params: PlantParams, period: float, **kw) -> None:
        self.emu = RigEmulator(params, period, idle_timeout=kw.pop("idle_timeout", 0.3), **kw)
        self.thread = threading.Thread(target=self.emu.serve, kwargs={"sessions": 1}, daemon=True)
        self.thread.start()

    @property
    def address(self) -> tuple[str, int]:
        return self.emu.address

    def join(self, stop: bool = False, finish: bool = False) -> dict:
        """Wait for the session to end; ``stop``: no session will come; ``finish``: the PC is done,
        the emulator handles what it already received (the final disabling commands) and ends the
        session now instead of after ``idle_timeout`` (:meth:`RigEmulator.finish`)."""
        if stop:  # no session will come
            self.emu.stop()
        elif finish:
            self.emu.finish()
        self.thread.join(5.0)
        self.emu.stop()
        self.emu.close()
        return self.emu.counters


def _serve(conn, params, period, kw) -> None:  # runs in the forked child
    emu = RigEmulator(params, period, **kw)

    def finish_when_asked() -> None:  # ProcessEmulator.join(finish=True)
        with contextlib.suppress(EOFError, OSError):
            if conn.recv() == "finish":
                emu.finish()

    threading.Thread(target=finish_when_asked, daemon=True).start()
    conn.send(emu.address)
    try:
        emu.serve(sessions=1)
    finally:
        emu.close()
        conn.send(emu.counters)


class ProcessEmulator:
    """A real-time emulator in a forked process (own GIL, can be killed)."""

    def __init__(self, params: PlantParams, period: float, log: Path | None = None,
                 faults: FaultConfig | None = None, **kw) -> None:
        self.parent, child = mp.get_context("fork").Pipe()
        kw = {"realtime": True, "idle_timeout": 0.5, "faults": faults, "command_log": log, **kw}
        self.proc = mp.get_context("fork").Process(target=_serve, args=(child, params, period, kw),
                                                   daemon=True)
        self.proc.start()
        if not self.parent.poll(20.0):
            raise RuntimeError("emulator process did not start")
        self.address = self.parent.recv()
        self.log = log

    def kill(self) -> None:
        self.proc.kill()

    def join(self, finish: bool = False) -> dict | None:
        """Wait for the session to end (``finish``: the PC is done: see :meth:`ThreadEmulator.join`)."""
        if finish:
            with contextlib.suppress(OSError):
                self.parent.send("finish")
        self.proc.join(10.0)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(2.0)
        try:
            return self.parent.recv() if self.parent.poll(0.1) else None
        except EOFError:  # killed
            return None


def udp_plant(address, params: PlantParams, period: float, **kw) -> UDPPlant:
    return UDPPlant(address[0], address[1], period, limits_of(params), **kw)


def assert_commands_safe(log: Path, params: PlantParams, period: float,
                         sent: list | None = None) -> np.ndarray:
    """Every command the emulator received is finite and within the velocity limit, consecutive
    commands change by at most the acceleration limit times Ts, and the last one disables.

    With ``sent`` (the UDPPlant's own record), the slew is checked on the sequence sent and every
    command received must be one of them (commands may be lost, duplicated or reordered on the way);
    without it, on the received sequence (a link that only loses measurements). Returns the log."""
    cmds = read_command_log(log)
    assert cmds.size > 0
    assert np.all(np.isfinite(cmds["v_bar"])), "non-finite command received"
    assert np.max(np.abs(cmds["v_bar"])) <= params.velocity_limit * (1 + 1e-9)
    if sent is None:
        vb = cmds["v_bar"]
        assert cmds["flags"][-1] & CMD_ENABLE == 0, "the last command must disable"
    else:
        sent_set = {(s, v, f) for s, v, _, f in sent}
        assert all((int(c["seq"]), float(c["v_bar"]), int(c["flags"])) in sent_set for c in cmds)
        vb = np.array([c[1] for c in sent])
        assert sent[-1][3] & CMD_ENABLE == 0, "the last command must disable"
    dv = np.abs(np.diff(vb))
    assert dv.max(initial=0.0) <= params.acceleration_limit * period * (1 + 1e-6) + 1e-12, dv.max()
    assert vb[-1] == 0.0
    return cmds
