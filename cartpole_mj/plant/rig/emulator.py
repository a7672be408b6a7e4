"""The rig emulator: the MuJoCo plant behind the wire format, on a UDP socket.

It behaves as the rig firmware must (``docs/results/rig.md``):

* a HELLO (with the control period and, for the emulator, the initial state) starts a session; the
  answer is an ACK, then MEASUREMENT 0. The ACK rejects (a NACK naming the field, see
  :data:`~cartpole_mj.plant.rig.wire.REJECT_REASONS`) a period that differs or is not finite, an initial
  state that is not finite or outside the plant's range (``|theta| <= 100 rad``,
  ``|theta_dot| <= 100 rad/s``, ``|x_c| <= track_half_length``, ``|x_c_dot| <= velocity_limit``, the
  ranges of :class:`~cartpole_mj.compose.simulate.RunConfig`), and any HELLO that does not come from the
  configured peer (``peer``; by default any loopback address) or arrives during another's session;
* **lockstep** (``realtime=False``): each COMMAND echoing the current sequence number advances the
  plant one period and produces the next MEASUREMENT, so a run over loopback is the direct MuJoCo run,
  number for number;
* **real time** (``realtime=True``): the emulator is the clock master. Its clock starts at the first
  COMMAND; at every tick it applies the newest command, steps the plant one period and sends the next
  MEASUREMENT (flag ``RIG_LATE_COMMAND`` if the command for the previous one had not arrived);
* a command is followed only while ``CMD_ENABLE`` is set and no stop is latched; the command is held
  only for ``watchdog`` seconds, after which the emulator latches ``RIG_WATCHDOG`` and stops by
  itself; ``CMD_ESTOP`` latches an e-stop. Every stop ramps ``v_bar`` to 0 at the deceleration limit;
* the emulator enforces its own limits (velocity clip, slew limit ``acceleration * Ts``) whatever
  arrives; a session without any command for ``idle_timeout`` ends (streaming stops);
* the plant is checked after every step (:meth:`MuJoCoPlant.instability`): when MuJoCo found the
  simulation unstable (and reset it) or the plant left its joint range, the emulator latches
  ``RIG_FAULT``, stops following commands and sends NaN states from then on, so the PC never sees
  a measurement of a reset plant as a normal one;
* **end stops** (the rig's limit switches): a cart at or beyond its own track end
  (``|x_c| >= track_half_length``, whatever the PC believes the track to be) latches ``RIG_FAULT``
  (counted in ``end_stops``; :attr:`RigEmulator.fault` says where): the emulator stops following
  commands and ramps to zero by itself, and keeps sending the (real, finite) measurements.

Every valid command received can be logged to a binary file (:func:`read_command_log`), and
:class:`FaultConfig` injects link faults (drop, duplicate, reorder, corrupt, NaN, jumps, silence).
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import math
import os
import random
import select
import socket
import struct
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.plant.rig.wire import (
    CMD_ENABLE,
    CMD_ESTOP,
    MAX_PACKET,
    RIG_ENABLED,
    RIG_ESTOP,
    RIG_FAULT,
    RIG_LATE_COMMAND,
    RIG_STOPPING,
    RIG_WATCHDOG,
    SIZES,
    CommandPacket,
    Hello,
    WireError,
    decode,
    encode_ack,
    encode_measurement,
)

__all__ = ["COMMAND_LOG_DTYPE", "THETA_BOUND", "THETA_DOT_BOUND", "FaultConfig", "RigEmulator",
           "read_command_log", "resolve_peer"]

THETA_BOUND = 100.0
"""Largest ``|theta|`` [rad] a HELLO may ask for (as :class:`~cartpole_mj.compose.simulate.RunConfig`)."""
THETA_DOT_BOUND = 100.0
"""Largest ``|theta_dot|`` [rad/s] a HELLO may ask for (as
:class:`~cartpole_mj.compose.simulate.RunConfig`)."""
_NAN_STATE = ExplicitState(math.nan, math.nan, math.nan, math.nan)
SOURCE_RATE = 100.0
"""Datagrams per second parsed from each foreign source (HELLOs of new clients, junk); more are
dropped unparsed and counted in ``flood_dropped``."""
SOURCE_BURST = 20.0
"""Burst allowance of :data:`SOURCE_RATE`."""
LISTEN_BATCH = 64
"""Datagrams read from the listening socket per poll (bounds the time a flood can take)."""
LISTEN_INTERVAL = 0.002
"""During a session the listening socket is read at most this often [s]; the peer's socket always."""
PEER_BATCH = 1024
"""Datagrams read from the session peer's socket per poll."""
SIZES_SET = frozenset(SIZES.values())
_MASK = 0xFFFFFFFF
_HALF = 0x80000000
_LOG = struct.Struct("<dIddI")
COMMAND_LOG_DTYPE = np.dtype([("t", "<f8"), ("seq", "<u4"), ("v_bar", "<f8"), ("v", "<f8"),
                              ("flags", "<u4")])
"""One record per valid command received: emulator plant time, echoed seq, v_bar, v, flags."""


def _open_log(path: Path) -> int:
    """Open the command log for appending; a FIFO without a reader fails at once (no hang), and a
    file that is not regular (or a character device such as /dev/null) is refused."""
    import stat

    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(str(path), os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NONBLOCK, 0o644)
    mode = os.fstat(fd).st_mode
    if not (stat.S_ISREG(mode) or stat.S_ISCHR(mode)):
        os.close(fd)
        raise OSError(errno.EINVAL, "not a regular file")
    os.set_blocking(fd, True)
    return fd


def read_command_log(path: str | Path) -> np.ndarray:
    """The commands logged by an emulator (structured array, :data:`COMMAND_LOG_DTYPE`)."""
    data = Path(path).read_bytes()
    whole = len(data) - len(data) % COMMAND_LOG_DTYPE.itemsize
    return np.frombuffer(data[:whole], dtype=COMMAND_LOG_DTYPE)


@dataclass(frozen=True)
class FaultConfig:
    """Link faults injected by the emulator (rates are probabilities per datagram).

    ``direction`` selects the datagrams affected by the rates: ``measurements`` (rig -> PC),
    ``commands`` (PC -> rig, applied on receipt) or ``both``. ``nan_at`` / ``jump_at``: measurement
    sequence numbers whose theta becomes NaN / whose x_c jumps by ``jump_size`` (checksum valid);
    ``silent_after``: no measurement is sent after this sequence number (a dead link).
    """

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    direction: str = "both"
    seed: int = 0
    nan_at: int | None = None
    jump_at: int | None = None
    jump_size: float = 0.3
    silent_after: int | None = None

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder", "corrupt"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value <= 1.0):
                raise ParameterError(name, f"must be a probability in [0, 1], got {value!r}")
        if self.direction not in ("measurements", "commands", "both"):
            raise ParameterError("direction", f"must be measurements, commands or both, got "
                                 f"{self.direction!r}")

    @property
    def any_rate(self) -> bool:
        return bool(self.drop or self.duplicate or self.reorder or self.corrupt)


class _Injector:
    """Applies the rate faults of a :class:`FaultConfig` to a stream of datagrams."""

    def __init__(self, faults: FaultConfig, salt: int) -> None:
        self.f = faults
        self.rng = random.Random(faults.seed * 1000003 + salt)
        self.held: bytes | None = None

    def __call__(self, data: bytes) -> list[bytes]:
        f, rng = self.f, self.rng
        if rng.random() < f.drop:
            return []
        if rng.random() < f.corrupt:
            b = bytearray(data)
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
            data = bytes(b)
        out = [data, data] if rng.random() < f.duplicate else [data]
        if self.held is not None:
            out.append(self.held)
            self.held = None
        elif rng.random() < f.reorder:
            self.held = out.pop(0)
        return out


class RigEmulator:
    """The emulated rig (see module docstring).

    Parameters
    ----------
    params : PlantParams
        The plant (limits included).
    control_period : float
        ``Ts`` [s] (a multiple of ``params.timestep``); HELLOs asking for another period are rejected.
    host, port : str, int
        Where to listen (``port=0``: an ephemeral port; see :attr:`address`).
    realtime : bool
        Clock master at ``1 / control_period`` Hz instead of lockstep.
    watchdog : float
        Seconds a command is held without a new one before the emulator stops by itself.
    idle_timeout : float
        Seconds without any command after which a session ends.
    faults : FaultConfig, optional
        Injected link faults.
    command_log : path, optional
        Binary log of every valid command received (appended, unbuffered).
    spin : float
        Real time only: the last ``spin`` seconds before a tick are busy-waited for a precise clock.
    peer : str or (str, int), optional
        The only client whose HELLO is accepted: a host (any port) or ``(host, port)``; the host is
        resolved once, here. Default: any loopback address (127.0.0.0/8, ::1).
    warn : callable, optional
        Called once with a message when the command log cannot be written any more (a full disk):
        the emulator serves on without it (default: :func:`warnings.warn`). A log that cannot be
        opened is a :class:`ParameterError` (field ``command_log``) here.
    plant : Plant, optional
        The plant served instead of ``MuJoCoPlant(params, control_period)``: any object with the
        :class:`~cartpole_mj.plant.base.Plant` port's ``reset`` and ``step`` (e.g. a hand-written MJCF
        driven by its own ``mj_step`` loop); ``params`` still gives the emulator's limits and track, and
        a ``plant.instability()`` method, if it has one, is checked after every step.
    """

    def __init__(self, params: PlantParams | None = None, control_period: float = 0.001, *,
                 host: str = "127.0.0.1", port: int = 0, realtime: bool = False, watchdog: float = 0.05,
                 idle_timeout: float = 1.0, faults: FaultConfig | None = None,
                 command_log: str | Path | None = None, spin: float = 2e-4,
                 peer: str | tuple[str, int | None] | None = None,
                 warn: Callable[[str], None] | None = None, plant: object | None = None) -> None:
        for name, value in (("watchdog", watchdog), ("idle_timeout", idle_timeout)):
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(name, f"must be > 0 s, got {value!r}")
        if not (isinstance(port, int) and 0 <= port < 65536):
            raise ParameterError("port", f"must be in 0..65535, got {port!r}")
        if not (isinstance(host, str) and host.strip()):
            raise ParameterError("host", f"must be an explicit address (e.g. 127.0.0.1; 0.0.0.0 for "
                                 f"every interface), got {host!r}")
        faults = faults or FaultConfig()
        if not realtime and (faults.drop or faults.reorder or faults.corrupt):
            raise ParameterError("faults", "drop, reorder and corrupt need the real-time emulator: in "
                                 "lockstep a lost datagram stalls the session (both sides wait)")
        self.allowed_peer = resolve_peer(peer)
        self.params = params or PlantParams()
        self.plant = MuJoCoPlant(self.params, control_period) if plant is None else plant
        self._instability = getattr(self.plant, "instability", None)
        self._t_plant = 0.0
        self.control_period = control_period
        self.realtime = realtime
        self.watchdog = watchdog
        self.idle_timeout = idle_timeout
        self.faults = faults
        self.spin = max(0.0, spin)
        self._vmax = self.params.velocity_limit
        self._dv = self.params.acceleration_limit * control_period
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise ParameterError("port", f"cannot listen on {host}:{port}: {exc}") from exc
        self.sock.setblocking(False)
        self.address: tuple[str, int] = self.sock.getsockname()
        self._log_fd = None
        self.command_log = None if command_log is None else Path(command_log)
        self.log_error: str | None = None
        """Why the command log stopped (a failed write: ENOSPC, EIO, ...); None while it works."""
        self._warn = warn
        if command_log is not None:
            try:
                self._log_fd = _open_log(self.command_log)
            except OSError as exc:
                self.sock.close()
                raise ParameterError("command_log", f"cannot open {command_log}: "
                                     f"{exc.strerror or exc}") from exc
        self._buf = bytearray(MAX_PACKET + 1)
        self._view = memoryview(self._buf)
        self._session: socket.socket | None = None  # connected to the session's peer (see _open_session)
        self._limiter = _SourceLimiter(SOURCE_RATE, SOURCE_BURST)
        self._next_listen = 0.0
        self._stop = threading.Event()
        self._finish = threading.Event()
        self.counters = {"sessions": 0, "commands": 0, "corrupted": 0, "late_commands": 0,
                         "watchdog_trips": 0, "overruns": 0, "measurements_sent": 0, "rejected": 0,
                         "plant_faults": 0, "end_stops": 0, "unlogged_commands": 0, "flood_dropped": 0}
        self.plant_fault: str | None = None
        self.fault: str | None = None
        """Why ``RIG_FAULT`` is latched in the current session (None if it is not)."""
        self._reset_session(None)

    # --- public -------------------------------------------------------------------------------
    def serve(self, sessions: int | None = None) -> None:
        """Serve sessions until :meth:`stop` (or ``sessions`` sessions have ended)."""
        pending: tuple[Hello, tuple] | None = None
        done = 0
        while not self._stop.is_set() and (sessions is None or done < sessions):
            if pending is None:
                finishing = self._finish.is_set()
                pending = self._wait_hello(0.0 if finishing else 0.1)
                if pending is None and finishing:
                    return
                if pending is None:
                    continue
            hello, peer = pending
            if not self._accept(hello, peer):
                pending = None
                continue
            self.counters["sessions"] += 1
            try:
                pending = self._run_session()
            finally:
                self._close_session()
            done += 1

    def stop(self) -> None:
        """Ask :meth:`serve` to return (from another thread)."""
        self._stop.set()

    def finish(self) -> None:
        """Ask :meth:`serve` to return once the datagrams already received are handled (from another
        thread): the current session takes every command still queued (they are counted and logged,
        e.g. the PC's final disabling commands) and ends without waiting ``idle_timeout``; a HELLO
        still queued is answered and its session ends in the same way. For a caller whose PC has
        finished (its datagrams are queued when its ``send`` returns, on loopback); :meth:`stop`
        drops what is queued."""
        self._finish.set()

    def close(self) -> None:
        """Close the sockets and the command log."""
        self._close_session()
        self.sock.close()
        if self._log_fd is not None:
            os.close(self._log_fd)
            self._log_fd = None

    # --- session --------------------------------------------------------------------------------
    def _reset_session(self, peer: tuple | None) -> None:
        self.peer = peer
        self.seq = 0
        self.applied = 0.0
        self.enabled = False
        self.latched = 0
        self.cmd: CommandPacket | None = None
        self.cmd_wall = 0.0
        self.last_activity = time.monotonic()
        self._out = _Injector(self.faults, 1) if self.faults.direction != "commands" else None
        self._in = _Injector(self.faults, 2) if self.faults.direction != "measurements" else None

    def _wait_hello(self, timeout: float) -> tuple[Hello, tuple] | None:
        for pkt, addr in self._receive(timeout):
            if isinstance(pkt, Hello):
                return pkt, addr
        return None

    def accepts_peer(self, addr: tuple) -> bool:
        """Whether ``addr`` is the configured peer (see ``peer``)."""
        allowed = self.allowed_peer
        if allowed is None:
            try:
                return ipaddress.ip_address(addr[0]).is_loopback
            except ValueError:
                return False
        host, port = allowed
        return addr[0] == host and (port is None or addr[1] == port)

    def hello_problem(self, hello: Hello) -> int:
        """The reject reason for ``hello`` (a key of ``REJECT_REASONS``), 0 if it is acceptable."""
        if not abs(hello.period - self.control_period) <= 1e-12:  # NaN fails this comparison too
            return 1
        x = hello.x0
        if not all(math.isfinite(c) for c in x):
            return 2
        if not abs(x.theta) <= THETA_BOUND:
            return 4
        if not abs(x.x_c) <= self.params.track_half_length:
            return 5
        if not abs(x.theta_dot) <= THETA_DOT_BOUND:
            return 6
        if not abs(x.x_c_dot) <= self._vmax:
            return 7
        return 0

    def _accept(self, hello: Hello, peer: tuple) -> bool:
        reason = 8 if not self.accepts_peer(peer) else self.hello_problem(hello)
        if reason:
            self.counters["rejected"] += 1
            self._sendto(encode_ack(hello.seq, self.control_period, False, reason), peer)
            return False
        self._reset_session(peer)
        self._open_session(peer)
        self.plant_fault = None
        self.fault = None
        meas = self.plant.reset(hello.x0)
        self._t_plant = meas.t
        v0 = hello.x0.x_c_dot
        self.applied = max(-self._vmax, min(self._vmax, v0))
        self._sendto(encode_ack(hello.seq, self.control_period, True, lockstep=not self.realtime), peer)
        self._first = (meas.t, meas.x, meas.force, 0)
        self._send_measurement(*self._first)
        return True

    def _busy(self, hello: Hello, addr: tuple) -> bool:
        """A HELLO from another address during a session is rejected (one PC drives the rig)."""
        if addr == self.peer:
            return False
        self.counters["rejected"] += 1
        reason = 3 if self.accepts_peer(addr) else 8
        self._sendto(encode_ack(hello.seq, self.control_period, False, reason), addr)
        return True

    def _run_session(self) -> tuple[Hello, tuple] | None:
        """Serve the accepted session; returns a new HELLO that interrupted it, if any."""
        if self.realtime:
            return self._run_realtime()
        return self._run_lockstep()

    def _run_lockstep(self) -> tuple[Hello, tuple] | None:
        while not self._stop.is_set():
            if self._finish.is_set():
                return self._drain(lockstep=True)
            if time.monotonic() - self.last_activity > self.idle_timeout:
                return None
            session = self._poll(0.05, lockstep=True)
            if session is not None:
                return session
        return None

    def _drain(self, lockstep: bool) -> tuple[Hello, tuple] | None:
        """:meth:`finish`: handle every datagram already queued (the listening socket's too), then end
        the session (a HELLO among them is returned, as :meth:`_poll` does)."""
        while True:
            self._next_listen = 0.0
            packets = self._receive(0.0)
            if not packets:
                return None
            session = self._handle(packets, lockstep)
            if session is not None:
                return session

    def _poll(self, timeout: float, lockstep: bool = False) -> tuple[Hello, tuple] | None:
        """Handle the packets that arrive within ``timeout``.

        Commands from the peer are taken (in lockstep, the one answering the current measurement
        advances one period); a HELLO of a new session is returned, a busy one refused.
        """
        return self._handle(self._receive(timeout), lockstep)

    def _handle(self, packets: list[tuple[object, tuple]], lockstep: bool) -> tuple[Hello, tuple] | None:
        for pkt, addr in packets:
            if isinstance(pkt, Hello):
                if self._busy(pkt, addr):
                    continue
                return pkt, addr
            if isinstance(pkt, CommandPacket) and addr == self.peer:
                self._take_command(pkt)
                if lockstep and pkt.seq == self.seq:
                    self._advance(pkt, late=False)
        return None

    def _run_realtime(self) -> tuple[Hello, tuple] | None:
        ts = self.control_period
        next_tick = None
        resent = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            if self._finish.is_set():
                return self._drain(lockstep=False)
            if time.monotonic() - self.last_activity > self.idle_timeout:
                return None
            timeout = 0.05 if next_tick is None else next_tick - now - self.spin
            n_commands = self.counters["commands"]
            session = self._poll(max(0.0, timeout))
            if session is not None:
                return session
            if next_tick is None and self.counters["commands"] > n_commands:
                next_tick = time.perf_counter() + ts  # the clock starts at the first command
            if next_tick is None:
                if time.perf_counter() - resent > 0.02:  # measurement 0 may have been lost: repeat it
                    self._send_measurement(*self._first)
                    resent = time.perf_counter()
                continue
            if time.perf_counter() < next_tick - self.spin:
                continue  # woken by a command: sleep again until the spin window
            while time.perf_counter() < next_tick:  # short spin for a precise tick
                session = self._poll(0.0)
                if session is not None:
                    return session
            # a command is late if the PC is driving (enabled) and has not answered the last measurement
            late = self.enabled and (self.cmd is None or self.cmd.seq != self.seq)
            if self.enabled and time.monotonic() - self.cmd_wall > self.watchdog \
                    and not self.latched & RIG_WATCHDOG:
                self.latched |= RIG_WATCHDOG
                self.counters["watchdog_trips"] += 1
            self._advance(self.cmd, late)
            next_tick += ts
            if time.perf_counter() - next_tick > ts:
                self.counters["overruns"] += 1
                next_tick = time.perf_counter() + ts
        return None

    def _take_command(self, pkt: CommandPacket) -> None:
        self.last_activity = time.monotonic()
        self.counters["commands"] += 1
        if self._log_fd is not None:
            self._log(_LOG.pack(self._t_plant, pkt.seq, pkt.v_bar, pkt.v, pkt.flags))
        elif self.log_error is not None:
            self.counters["unlogged_commands"] += 1
        if self.cmd is not None:
            d = (pkt.seq - self.cmd.seq) & _MASK
            if d >= _HALF:  # older than the command already taken
                return
        if ((self.seq - pkt.seq) & _MASK) >= _HALF:  # answers a measurement not sent yet
            return
        self.cmd = pkt
        self.cmd_wall = time.monotonic()
        if pkt.flags & CMD_ESTOP:
            self.latched |= RIG_ESTOP
        self.enabled = bool(pkt.flags & CMD_ENABLE)

    def _log(self, record: bytes) -> None:
        """Append one record; a failed or short write (full disk) ends the log, never the session."""
        fd = self._log_fd
        try:
            n = os.write(fd, record)
            if n != len(record):  # a torn record would misalign every later one: cut it off
                os.ftruncate(fd, os.lseek(fd, 0, os.SEEK_END) - n)
                raise OSError(errno.ENOSPC, f"short write ({n} of {len(record)} bytes)")
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.close(fd)
            self._log_fd = None
            self.log_error = f"{exc.strerror or exc}"
            self.counters["unlogged_commands"] += 1
            message = (f"cannot write the command log {self.command_log}: {self.log_error}; serving on, "
                       "commands are no longer logged")
            if self._warn is not None:
                self._warn(message)
            else:
                warnings.warn(message, RuntimeWarning, stacklevel=2)

    def _advance(self, cmd: CommandPacket | None, late: bool) -> None:
        """Apply the command (within the rig's own limits), step one period, send the measurement."""
        prev = self.applied
        following = self.enabled and not self.latched and cmd is not None
        target = cmd.v_bar if following else 0.0
        if not math.isfinite(target):
            self.latched |= RIG_FAULT
            self.fault = self.fault or f"non-finite command v_bar = {target!r}"
            target = 0.0
        target = max(-self._vmax, min(self._vmax, target))
        dv = self._dv
        if target - prev > dv * (1.0 + 1e-9):
            target = prev + dv
        elif prev - target > dv * (1.0 + 1e-9):
            target = prev - dv
        self.applied = target
        v = cmd.v if following and math.isfinite(cmd.v) else (target - prev) / self.control_period
        meas = self.plant.step(target, v)
        self._t_plant = meas.t
        if self.plant_fault is None and self._instability is not None:
            self.plant_fault = self._instability()
            if self.plant_fault is not None:  # the plant is no longer the experiment's: a latched fault
                self.latched |= RIG_FAULT
                self.counters["plant_faults"] += 1
        if self.plant_fault is not None:
            if self.fault is None:
                self.fault = self.plant_fault
            meas = meas._replace(x=_NAN_STATE, force=math.nan)
        elif not self.latched & RIG_FAULT and abs(meas.x.x_c) >= self.params.track_half_length:
            # the end stop's limit switch: a latched fault; the emulator brakes by itself
            self.latched |= RIG_FAULT
            self.counters["end_stops"] += 1
            self.fault = (f"end stop: x_c = {meas.x.x_c:+.4f} m at t = {meas.t:.3f} s, track end "
                          f"+-{self.params.track_half_length:g} m")
        self.seq = (self.seq + 1) & _MASK
        flags = self.latched
        if following and not self.latched:
            flags |= RIG_ENABLED
        elif target != 0.0:
            flags |= RIG_STOPPING
        if late:
            flags |= RIG_LATE_COMMAND
            self.counters["late_commands"] += 1
        self._send_measurement(meas.t, meas.x, meas.force, flags)

    def _send_measurement(self, t: float, x: ExplicitState, force: float, flags: int) -> None:
        f = self.faults
        seq = self.seq
        if f.silent_after is not None and seq > f.silent_after:
            return
        if f.nan_at is not None and seq == f.nan_at:
            x = x._replace(theta=math.nan)
        if f.jump_at is not None and seq == f.jump_at:
            x = x._replace(x_c=x.x_c + f.jump_size)
        data = encode_measurement(seq, t, x, force, flags)
        for d in (self._out(data) if self._out is not None and f.any_rate else (data,)):
            self._sendto(d, self.peer)
        self.counters["measurements_sent"] += 1

    # --- socket -------------------------------------------------------------------------------
    def _open_session(self, peer: tuple) -> None:
        """A second socket on the emulator's port, connected to ``peer``: the kernel delivers the
        peer's datagrams to it (a connected socket wins the lookup) and everything else to the
        listening socket, so a flood from other sources cannot fill the session's receive buffer.
        The port is shared (SO_REUSEPORT) only while this socket is bound; without SO_REUSEPORT the
        listening socket serves the session too."""
        self._close_session()
        reuse = getattr(socket, "SO_REUSEPORT", None)
        if reuse is None:
            return
        sess = socket.socket(self.sock.family, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, reuse, 1)
            sess.setsockopt(socket.SOL_SOCKET, reuse, 1)
            sess.bind(self.address)
            sess.connect(peer)
            sess.setsockopt(socket.SOL_SOCKET, reuse, 0)
            sess.setblocking(False)
        except OSError:
            sess.close()
            return
        finally:
            with contextlib.suppress(OSError):  # the port is exclusive again
                self.sock.setsockopt(socket.SOL_SOCKET, reuse, 0)
        self._session = sess

    def _close_session(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None

    def _sendto(self, data: bytes, addr: tuple | None) -> None:
        if addr is None:
            return
        with contextlib.suppress(OSError):  # peer gone or buffer full: a real link loses it too
            if self._session is not None and addr == self.peer:
                self._session.send(data)
            else:
                self.sock.sendto(data, addr)

    def _receive(self, timeout: float) -> list[tuple[object, tuple]]:
        """Decoded datagrams: the session peer's first (all of them), then at most
        :data:`LISTEN_BATCH` from the listening socket, read at most every :data:`LISTEN_INTERVAL`
        during a session and rate-limited per source before any parsing (:class:`_SourceLimiter`)."""
        out: list[tuple[object, tuple]] = []
        sess = self._session
        try:
            ready, _, _ = select.select([sess if sess is not None else self.sock], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            return out
        if sess is None:
            if ready:
                self._read_listening(out, time.monotonic())
            return out
        if ready:
            self._read_peer(sess, out)
        now = time.monotonic()
        if now >= self._next_listen:
            self._next_listen = now + LISTEN_INTERVAL
            self._read_listening(out, now)
        return out

    def _decode_peer(self, data: bytes, addr: tuple, out: list) -> None:
        inject = self._in if self.faults.any_rate else None
        for d in (inject(data) if inject is not None else (data,)):
            try:
                out.append((decode(d), addr))
            except WireError:
                self.counters["corrupted"] += 1

    def _read_peer(self, sock: socket.socket, out: list) -> None:
        addr = self.peer
        for _ in range(PEER_BATCH):
            try:
                n = sock.recv_into(self._buf)
            except OSError:  # BlockingIOError (drained), ConnectionRefusedError (peer gone), ...
                return
            self._decode_peer(bytes(self._buf[:n]), addr, out)

    def _read_listening(self, out: list, now: float) -> None:
        allow = self._limiter.allow
        for _ in range(LISTEN_BATCH):
            try:
                n, addr = self.sock.recvfrom_into(self._buf)
            except OSError:
                return
            if addr == self.peer:  # no session socket (or a datagram queued before it existed)
                self._decode_peer(bytes(self._buf[:n]), addr, out)
                continue
            if n not in SIZES_SET or not allow(addr, now):  # junk or a flood: dropped before parsing
                self.counters["flood_dropped" if n in SIZES_SET else "corrupted"] += 1
                continue
            try:
                out.append((decode(self._view[:n]), addr))
            except WireError:
                self.counters["corrupted"] += 1


class _SourceLimiter:
    """Token bucket per source address: ``rate`` datagrams/s, bursts of ``burst`` (bounded table)."""

    def __init__(self, rate: float, burst: float, max_sources: int = 4096) -> None:
        self.rate, self.burst, self.max_sources = rate, burst, max_sources
        self.buckets: dict[tuple, list[float]] = {}

    def allow(self, addr: tuple, now: float) -> bool:
        b = self.buckets.get(addr)
        if b is None:
            if len(self.buckets) >= self.max_sources:
                self.buckets.clear()
            self.buckets[addr] = [self.burst - 1.0, now]
            return True
        tokens = min(self.burst, b[0] + (now - b[1]) * self.rate)
        b[1] = now
        if tokens >= 1.0:
            b[0] = tokens - 1.0
            return True
        b[0] = tokens
        return False


def resolve_peer(peer: str | tuple[str, int | None] | None) -> tuple[str, int | None] | None:
    """``peer`` as ``(ip, port or None)``, the host resolved once; ``"HOST[:PORT]"`` is parsed.

    Raises :class:`ParameterError` (field ``peer``) when it cannot be parsed or resolved.
    """
    if peer is None:
        return None
    if isinstance(peer, str):
        text = peer.strip()
        host, port = text, None
        if text.startswith("["):  # [v6]:port
            host, _, rest = text[1:].partition("]")
            if rest:
                port = rest.removeprefix(":")
        elif text.count(":") == 1:
            host, port = text.split(":")
        if port is not None:
            if not port.isdigit() or not 0 < int(port) < 65536:
                raise ParameterError("peer", f"port must be in 1..65535, got {peer!r}")
            port = int(port)
        peer = (host, port)
    host, port = peer
    if not host:
        raise ParameterError("peer", f"must name a host, got {peer!r}")
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as exc:
        raise ParameterError("peer", f"cannot resolve {host!r}: {exc}") from exc
    v4 = [i[4][0] for i in infos if i[0] == socket.AF_INET]
    return (v4[0] if v4 else infos[0][4][0]), port
