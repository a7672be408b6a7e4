"""A :class:`~cartpole_mj.plant.base.Plant` that talks to the rig (or its emulator) over UDP.

The rig is the clock master: after the HELLO / ACK handshake it sends a MEASUREMENT every period and
the loop answers each with a COMMAND echoing its sequence number (:mod:`cartpole_mj.plant.rig.wire`).
:meth:`UDPPlant.step` sends the command for the newest measurement, then waits for the next one:

* datagrams that do not decode are counted as corrupted and ignored; repeats and older sequence
  numbers as duplicated / out-of-order; gaps as lost;
* if several new measurements are already queued (the loop was late), the newest is used and the
  others are counted as skipped (deadline misses);
* no new measurement for ``stale_periods`` periods, a refused connection (the rig is gone) or a rig
  status flag reporting e-stop / watchdog / fault raise :class:`~cartpole_mj.blocks.safety.PlantFault`, which
  the loop answers with a controlled stop.

Commands carry :data:`~cartpole_mj.plant.rig.wire.CMD_ENABLE` only between :meth:`UDPPlant.enable` (called by
the loop once the safety envelope is armed) and :meth:`UDPPlant.disable`: a plant nobody enabled
never moves the rig. Per period the latency from the ``recv`` of a measurement to the ``send`` of its
command is recorded in :attr:`UDPPlant.stats` (:class:`~cartpole_mj.plant.rig.stats.LinkStats`).
"""

from __future__ import annotations

import contextlib
import math
import random
import select
import socket
import time

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.safety import PlantFault
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError
from cartpole_mj.core.stopsignals import interruptible
from cartpole_mj.plant.base import Measurement
from cartpole_mj.plant.rig.stats import LinkStats
from cartpole_mj.plant.rig.wire import (
    ACK_LOCKSTEP,
    CMD_ENABLE,
    CMD_ESTOP,
    MAX_PACKET,
    RIG_ESTOP,
    RIG_FAULT,
    RIG_LATE_COMMAND,
    RIG_WATCHDOG,
    Ack,
    EncoderScale,
    MeasurementPacket,
    WireError,
    decode,
    encode_command,
    encode_hello,
)

__all__ = ["UDPPlant"]

_MASK = 0xFFFFFFFF
_HALF = 0x80000000
_RIG_STOP_FLAGS = {RIG_ESTOP: "e-stop", RIG_WATCHDOG: "watchdog", RIG_FAULT: "fault"}


class UDPPlant:
    """The rig adapter (see module docstring).

    Parameters
    ----------
    host, port : str, int
        Address of the rig (or ``cartpole-mj emulate``).
    control_period : float
        ``Ts`` [s]; the rig must run at this period (checked in the handshake).
    limits : CommandLimits
        Command limits of the rig (the scheme saturates to them; the safety envelope enforces them).
    stale_periods : int
        Periods without a new measurement before :class:`PlantFault` is raised.
    connect_timeout : float
        Seconds to wait for the ACK and the first measurement.
    deadline : float, optional
        Latency above which a command counts as a deadline miss [s] (default ``Ts``).
    encoder : EncoderScale, optional
        Scale factors for rigs that send raw encoder counts (MEASUREMENT_RAW).
    keep_sent : bool
        Keep every command sent in :attr:`sent` as ``(seq, v_bar, v, flags)`` (tests, audits).
    """

    def __init__(self, host: str, port: int, control_period: float, limits: CommandLimits, *,
                 stale_periods: int = 5, connect_timeout: float = 2.0, deadline: float | None = None,
                 encoder: EncoderScale | None = None, keep_sent: bool = False) -> None:
        if not (isinstance(port, int) and 0 < port < 65536):
            raise ParameterError("port", f"must be in 1..65535, got {port!r}")
        if not (math.isfinite(control_period) and control_period > 0):
            raise ParameterError("control_period", f"must be > 0, got {control_period!r}")
        if not (isinstance(stale_periods, int) and stale_periods >= 1):
            raise ParameterError("stale_periods", f"must be an integer >= 1, got {stale_periods!r}")
        self.address = (host, port)
        self.control_period = control_period
        self.limits = limits
        self.stale_periods = stale_periods
        self.connect_timeout = connect_timeout
        self.encoder = encoder
        self.stats = LinkStats(control_period, deadline)
        self.last_command: float | None = None
        self.rig_flags = 0
        self.sent: list[tuple[int, float, float, int]] | None = [] if keep_sent else None
        self._deadline = deadline
        self.lockstep = False
        self._stale_ms = self._stale_limit_ms()
        self._sock: socket.socket | None = None
        self._poll = select.poll()
        self._buf = bytearray(MAX_PACKET + 1)
        self._view = memoryview(self._buf)
        self._seq = 0
        self._t_recv = 0
        self._flags = 0
        self._enabled = False

    # --- Plant port -------------------------------------------------------------------------
    def reset(self, x0: ExplicitState) -> Measurement:
        """Handshake (HELLO with ``x0``, which only an emulator honours) and the first measurement."""
        self.close()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.connect(self.address)
        except OSError as exc:
            sock.close()
            raise PlantFault(f"rig {self._where()}: cannot connect ({exc})") from exc
        sock.setblocking(False)
        self._sock = sock
        self._poll = select.poll()
        self._poll.register(sock, select.POLLIN)
        self.stats = LinkStats(self.control_period, self._deadline)
        self._flags = 0
        self._enabled = False
        self.last_command = None
        nonce = random.getrandbits(32)
        hello = encode_hello(nonce, self.control_period, x0)
        end = time.monotonic() + self.connect_timeout
        ack = None
        busy = None
        first = None
        next_hello = 0.0
        while first is None:
            now = time.monotonic()
            if now >= end:
                if ack is None and busy is not None:  # still driven by another session at the end
                    raise PlantFault(f"rig {self._where()} rejected the session: {busy.reason} "
                                     f"(rig period {busy.period!r} s, ours {self.control_period!r} s) "
                                     f"for {self.connect_timeout} s")
                what = "no answer to HELLO" if ack is None else "no measurement after the ACK"
                raise PlantFault(f"rig {self._where()}: {what} within {self.connect_timeout} s")
            if ack is None and now >= next_hello:
                self._send(hello)
                next_hello = now + 0.1
            for pkt in self._receive_all(min(end, next_hello if ack is None else end) - now):
                if ack is None:
                    if isinstance(pkt, Ack) and pkt.seq == nonce:
                        if not pkt.accepted and pkt.reason == "busy":
                            busy = pkt  # the rig ends its previous session first: ask again until the timeout
                            continue
                        ack = pkt
                        if not ack.accepted:
                            raise PlantFault(
                                f"rig {self._where()} rejected the session: {ack.reason} "
                                f"(rig period {ack.period!r} s, ours {self.control_period!r} s)")
                elif isinstance(pkt, MeasurementPacket) and (
                        first is None or 0 < ((pkt.seq - first.seq) & _MASK) < _HALF):
                    first = pkt  # the newest one
        self.lockstep = bool(ack.flags & ACK_LOCKSTEP)  # type: ignore[union-attr]
        self._stale_ms = self._stale_limit_ms()
        self._seq = first.seq
        self._t_recv = time.perf_counter_ns()
        self.stats.recv_ns.append(self._t_recv)
        self.stats.spans.append(1)
        self.stats.rig_t.append(first.t)
        self.rig_flags = first.flags
        return Measurement(first.t, first.x, first.force)

    def step(self, v_bar: float, v: float) -> Measurement:
        """Send the command for the newest measurement, wait for the next one (see module docstring)."""
        stats = self.stats
        sent = time.perf_counter_ns()
        self._send(encode_command(self._seq, v_bar, v, self._flags))
        stats.latency_ns.append(sent - self._t_recv)
        if self.sent is not None:
            self.sent.append((self._seq, v_bar, v, self._flags))
        self.last_command = v_bar
        return self._next()

    def coast(self, v_bar: float, v: float) -> Measurement | None:
        """Send a command and wait at most one period for a new measurement; never raises.

        Used by the controlled stop once the link has failed: the ramp goes on at the PC's own clock
        (the rig may still hear us even if we no longer hear it).
        """
        seq = self._seq
        with contextlib.suppress(OSError, AttributeError):
            self._sock.send(encode_command(seq, v_bar, v, self._flags))  # type: ignore[union-attr]
        if self.sent is not None:
            self.sent.append((seq, v_bar, v, self._flags))
        self.last_command = v_bar
        saved = self._stale_ms
        self._stale_ms = max(1, math.ceil(self.control_period * 1e3))
        try:
            return self._next()
        except PlantFault:
            return None
        except (OSError, AttributeError):
            time.sleep(self.control_period)
            return None
        finally:
            self._stale_ms = saved

    def enable(self) -> None:
        """Let the following commands carry CMD_ENABLE (the loop calls this after the arm step)."""
        self._flags = CMD_ENABLE
        self._enabled = True

    def disable(self, estop: bool = False) -> None:
        """Send a command without CMD_ENABLE (with CMD_ESTOP if ``estop``) a few times; never raises."""
        self._flags = CMD_ESTOP if estop else 0
        if self._sock is None:
            self._enabled = False
            return
        pkt = encode_command(self._seq, 0.0, 0.0, self._flags)
        if self.sent is not None:
            self.sent.append((self._seq, 0.0, 0.0, self._flags))
        for _ in range(3):
            try:
                self._sock.send(pkt)
            except OSError:
                break
        self.last_command = 0.0
        self._enabled = False  # only now: close() sends it again if this was cut short

    def close(self) -> None:
        """Disable (if enabled) and close the socket."""
        if self._sock is not None:
            if self._enabled:
                self.disable(estop=bool(self._flags & CMD_ESTOP))
            self._sock.close()
            self._sock = None

    # --- internals --------------------------------------------------------------------------
    def _stale_limit_ms(self) -> int:
        """``stale_periods`` periods; a lockstep emulator waits for us, so then ``connect_timeout``."""
        if self.lockstep:
            return max(1, math.ceil(self.connect_timeout * 1e3))
        return max(1, math.ceil(self.stale_periods * self.control_period * 1e3))

    def _stale_what(self) -> str:
        """The limit that just ran out, as the user set it (periods, or the lockstep timeout)."""
        if self.lockstep:
            return f"{self._stale_ms} ms (the connect timeout: a lockstep rig answers every command at once)"
        return f"{self.stale_periods} periods ({self._stale_ms} ms)"

    def _wait(self, timeout_ms: int) -> list:
        """``poll`` for the next datagram; a stop signal (:mod:`cartpole_mj.core.stopsignals`) may end the
        wait at once: nothing of the period is consumed yet."""
        with interruptible():
            return self._poll.poll(timeout_ms)

    def _where(self) -> str:
        return f"{self.address[0]}:{self.address[1]}"

    def _send(self, data: bytes) -> None:
        try:
            self._sock.send(data)  # type: ignore[union-attr]
        except (BlockingIOError, ConnectionRefusedError):
            pass  # a full buffer loses this datagram like the network would; a refusal shows in recv
        except OSError as exc:
            raise PlantFault(f"rig {self._where()}: send failed ({exc})") from exc

    def _receive_all(self, timeout: float) -> list:
        """Decoded packets available within ``timeout`` seconds (handshake only)."""
        out = []
        if not self._poll.poll(max(0, math.ceil(timeout * 1e3))):
            return out
        while True:
            try:
                n = self._sock.recv_into(self._buf)  # type: ignore[union-attr]
            except BlockingIOError:
                return out
            except ConnectionRefusedError as exc:
                raise PlantFault(f"rig {self._where()} unreachable (connection refused)") from exc
            try:
                out.append(decode(self._view[:n], self.encoder))
            except WireError:
                self.stats.corrupted += 1

    def _next(self) -> Measurement:
        """The newest measurement after ``self._seq``; raises PlantFault when it does not come."""
        stats = self.stats
        sock = self._sock
        buf, view, enc = self._buf, self._view, self.encoder
        poll = self._wait
        got = None
        t_got = 0
        start_seq = self._seq
        wait_until = time.monotonic() + self._stale_ms * 1e-3
        while True:
            if got is None:
                remaining = wait_until - time.monotonic()
                if remaining <= 0 or not poll(math.ceil(remaining * 1e3)):
                    if time.monotonic() >= wait_until:
                        raise PlantFault(f"stale measurement: no packet from the rig {self._where()} "
                                         f"for {self._stale_what()}")
                    continue
            try:
                n = sock.recv_into(buf)  # type: ignore[union-attr]
            except BlockingIOError:
                if got is not None:
                    break
                continue
            except ConnectionRefusedError as exc:
                raise PlantFault(f"rig {self._where()} unreachable (connection refused): "
                                 "the rig or emulator is gone") from exc
            t = time.perf_counter_ns()
            try:
                pkt = decode(view[:n], enc)
            except WireError:
                stats.corrupted += 1
                continue
            if type(pkt) is not MeasurementPacket:
                stats.foreign += 1
                continue
            d = (pkt.seq - self._seq) & _MASK
            if d == 0:
                stats.duplicated += 1
                continue
            if d >= _HALF:
                stats.out_of_order += 1
                continue
            stats.lost += d - 1
            if got is not None:
                stats.skipped += 1
            self._seq = pkt.seq
            got, t_got = pkt, t
        self._t_recv = t_got
        stats.recv_ns.append(t_got)
        stats.spans.append((got.seq - start_seq) & _MASK)
        stats.rig_t.append(got.t)
        flags = got.flags
        self.rig_flags = flags
        if flags & RIG_LATE_COMMAND:
            stats.rig_late_commands += 1
        if self._enabled and flags & (RIG_ESTOP | RIG_WATCHDOG | RIG_FAULT):
            names = ", ".join(name for bit, name in _RIG_STOP_FLAGS.items() if flags & bit)
            raise PlantFault(f"the rig reports {names} (status flags 0x{flags:02x}) and stops by itself")
        return Measurement(got.t, got.x, got.force)
