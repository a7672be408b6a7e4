"""The rig wire format, version 1: fixed-size, little-endian, struct-packed UDP datagrams with CRC-32.

Every datagram starts with the same 8-byte header and ends with a CRC-32 (``zlib.crc32``, the
IEEE 802.3 polynomial) of all bytes before it::

    offset size type   field
    0      2    char   magic  b"CP"
    2      1    u8     version (1)
    3      1    u8     type   (1 HELLO, 2 ACK, 3 MEASUREMENT, 4 MEASUREMENT_RAW, 5 COMMAND)
    4      4    u32    seq

Packets (sizes include header and CRC):

* ``HELLO`` (PC -> rig, 56 B): ``period f64`` requested control period [s], ``x0`` 4 x f64 (theta, x_c,
  theta_dot, x_c_dot; the emulator resets to it, a real rig ignores it), ``flags u32`` (0).
  ``seq`` is a session nonce the ACK echoes.
* ``ACK`` (rig -> PC, 24 B): ``period f64`` the rig's period, ``flags u32`` (bit 0 accepted, bit 1
  lockstep emulator, bits 8-15 reject reason :data:`REJECT_REASONS`, naming the refused field).
* ``MEASUREMENT`` (rig -> PC, 64 B): ``t f64`` rig time since the HELLO [s], ``theta, x_c, theta_dot,
  x_c_dot f64`` (rad, m, rad/s, m/s, thesis conventions: theta = 0 upright), ``force f64`` [N] (NaN if
  unknown), ``flags u32`` (:data:`RIG_ENABLED` ...). ``seq`` counts periods from 0 at the HELLO.
* ``MEASUREMENT_RAW`` (rig -> PC, 64 B): as ``MEASUREMENT`` but ``theta, x_c`` as i64 encoder counts and
  ``theta_dot, x_c_dot`` as f64 counts/s; :class:`EncoderScale` (from the config) converts them.
* ``COMMAND`` (PC -> rig, 32 B): ``seq`` = the measurement it answers, ``v_bar f64`` velocity command
  [m/s], ``v f64`` its rate [m/s^2] (informative), ``flags u32`` (:data:`CMD_ENABLE`, :data:`CMD_ESTOP`).

:func:`decode` never raises anything but :class:`WireError` (its ``kind`` says why), whatever the bytes.
Values are not range-checked here: a NaN in a well-formed packet is the safety envelope's business.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import NamedTuple

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError

__all__ = [
    "ACK",
    "ACK_ACCEPTED",
    "ACK_LOCKSTEP",
    "CMD_ENABLE",
    "CMD_ESTOP",
    "COMMAND",
    "HELLO",
    "MAGIC",
    "MAX_PACKET",
    "MEASUREMENT",
    "MEASUREMENT_RAW",
    "REJECT_REASONS",
    "RIG_ENABLED",
    "RIG_ESTOP",
    "RIG_FAULT",
    "RIG_LATE_COMMAND",
    "RIG_STOPPING",
    "RIG_WATCHDOG",
    "SIZES",
    "VERSION",
    "Ack",
    "CommandPacket",
    "EncoderScale",
    "Hello",
    "MeasurementPacket",
    "WireError",
    "decode",
    "encode_ack",
    "encode_command",
    "encode_hello",
    "encode_measurement",
    "encode_measurement_raw",
]

MAGIC = b"CP"
VERSION = 1

HELLO, ACK, MEASUREMENT, MEASUREMENT_RAW, COMMAND = 1, 2, 3, 4, 5

# measurement flags (rig -> PC)
RIG_ENABLED = 1 << 0
"""The drive follows the commands (a COMMAND with CMD_ENABLE arrived and no stop is latched)."""
RIG_ESTOP = 1 << 1
"""An e-stop is latched (from a COMMAND or the rig's own button)."""
RIG_WATCHDOG = 1 << 2
"""No valid command arrived for the watchdog time; the rig stopped by itself (latched)."""
RIG_FAULT = 1 << 3
"""Rig-side fault (limit switch, drive error), latched."""
RIG_STOPPING = 1 << 4
"""The rig is ramping its velocity to zero on its own."""
RIG_LATE_COMMAND = 1 << 5
"""The command answering the previous measurement had not arrived by this measurement's tick."""

# command flags (PC -> rig)
CMD_ENABLE = 1 << 0
"""Follow ``v_bar``; without it the rig holds (ramps to) zero velocity."""
CMD_ESTOP = 1 << 1
"""Stop now (ramp to zero at the deceleration limit) and latch until the next HELLO."""

ACK_ACCEPTED = 1 << 0
"""The session is accepted."""
ACK_LOCKSTEP = 1 << 1
"""The rig is an emulator in lockstep: it waits for each command, so the PC has no deadline."""
REJECT_REASONS = {1: "control period not supported", 2: "initial state not finite",
                  3: "busy", 4: "x0.theta out of range", 5: "x0.x_c outside the track",
                  6: "x0.theta_dot out of range", 7: "x0.x_c_dot above the velocity limit",
                  8: "not the configured peer"}
"""ACK reject reasons (bits 8-15 of its flags); each names the HELLO field it refuses."""

_HEADER = "<2sBBI"
_CRC = struct.Struct("<I")
_BODY = {
    HELLO: struct.Struct(_HEADER + "d4dI"),
    ACK: struct.Struct(_HEADER + "dI"),
    MEASUREMENT: struct.Struct(_HEADER + "6dI"),
    MEASUREMENT_RAW: struct.Struct(_HEADER + "dqq3dI"),
    COMMAND: struct.Struct(_HEADER + "2dI"),
}
SIZES = {kind: s.size + _CRC.size for kind, s in _BODY.items()}
"""Datagram size [bytes] of each packet type."""
MAX_PACKET = max(SIZES.values())
_BY_SIZE: dict[int, tuple[int, ...]] = {}
for _kind, _size in SIZES.items():
    _BY_SIZE[_size] = (*_BY_SIZE.get(_size, ()), _kind)

_MEAS = _BODY[MEASUREMENT]
_CMD = _BODY[COMMAND]
_crc32 = zlib.crc32


class WireError(ValueError):
    """A datagram that is not a valid packet; ``kind`` is one of length, magic, version, type, checksum,
    scale."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind = kind


@dataclass(frozen=True, slots=True)
class EncoderScale:
    """Raw encoder counts -> thesis units: ``theta = theta_offset + counts * theta_per_count`` etc.

    ``theta_offset`` must make ``theta = 0`` the upright (for an encoder zeroed hanging down, ``pi``).
    """

    theta_per_count: float
    x_per_count: float
    theta_offset: float = 0.0
    x_offset: float = 0.0

    def __post_init__(self) -> None:
        for name in ("theta_per_count", "x_per_count", "theta_offset", "x_offset"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ParameterError(name, f"must be a finite number, got {value!r}")
        for name in ("theta_per_count", "x_per_count"):
            if getattr(self, name) == 0.0:
                raise ParameterError(name, "must not be 0")

    def state(self, theta_counts: int, x_counts: int, theta_dot_cps: float,
              x_dot_cps: float) -> ExplicitState:
        """The explicit state for raw counts and count rates."""
        return ExplicitState(self.theta_offset + theta_counts * self.theta_per_count,
                             self.x_offset + x_counts * self.x_per_count,
                             theta_dot_cps * self.theta_per_count, x_dot_cps * self.x_per_count)


class Hello(NamedTuple):
    seq: int
    period: float
    x0: ExplicitState
    flags: int


class Ack(NamedTuple):
    seq: int
    period: float
    flags: int

    @property
    def accepted(self) -> bool:
        return bool(self.flags & ACK_ACCEPTED)

    @property
    def reason(self) -> str:
        code = (self.flags >> 8) & 0xFF
        return REJECT_REASONS.get(code, f"reason code {code}")


class MeasurementPacket(NamedTuple):
    seq: int
    t: float
    x: ExplicitState
    force: float
    flags: int


class CommandPacket(NamedTuple):
    seq: int
    v_bar: float
    v: float
    flags: int


def _seal(body: bytes) -> bytes:
    return body + _CRC.pack(_crc32(body))


def encode_hello(seq: int, period: float, x0: ExplicitState, flags: int = 0) -> bytes:
    """HELLO datagram."""
    return _seal(_BODY[HELLO].pack(MAGIC, VERSION, HELLO, seq & 0xFFFFFFFF, period, *x0, flags))


def encode_ack(seq: int, period: float, accepted: bool, reason: int = 0, lockstep: bool = False) -> bytes:
    """ACK datagram (``reason`` a key of :data:`REJECT_REASONS` when not accepted)."""
    flags = (ACK_ACCEPTED | (ACK_LOCKSTEP if lockstep else 0)) if accepted else (reason & 0xFF) << 8
    return _seal(_BODY[ACK].pack(MAGIC, VERSION, ACK, seq & 0xFFFFFFFF, period, flags))


def encode_measurement(seq: int, t: float, x: ExplicitState, force: float, flags: int = 0) -> bytes:
    """MEASUREMENT datagram."""
    return _seal(_MEAS.pack(MAGIC, VERSION, MEASUREMENT, seq & 0xFFFFFFFF, t, x[0], x[1], x[2], x[3],
                            force, flags))


def encode_measurement_raw(seq: int, t: float, theta_counts: int, x_counts: int, theta_dot_cps: float,
                           x_dot_cps: float, force: float, flags: int = 0) -> bytes:
    """MEASUREMENT_RAW datagram (encoder counts)."""
    return _seal(_BODY[MEASUREMENT_RAW].pack(MAGIC, VERSION, MEASUREMENT_RAW, seq & 0xFFFFFFFF, t,
                                             theta_counts, x_counts, theta_dot_cps, x_dot_cps, force,
                                             flags))


def encode_command(seq: int, v_bar: float, v: float, flags: int) -> bytes:
    """COMMAND datagram."""
    return _seal(_CMD.pack(MAGIC, VERSION, COMMAND, seq & 0xFFFFFFFF, v_bar, v, flags))


def decode(data: bytes | bytearray | memoryview, encoder: EncoderScale | None = None
           ) -> Hello | Ack | MeasurementPacket | CommandPacket:
    """Decode one datagram. Raises :class:`WireError` (and nothing else) when it is not a valid packet.

    ``MEASUREMENT_RAW`` packets become :class:`MeasurementPacket` in thesis units with ``encoder``
    (``WireError`` kind ``scale`` without one).
    """
    n = len(data)
    kinds = _BY_SIZE.get(n)
    if kinds is None:
        raise WireError("length", f"{n} bytes is no packet size ({sorted(_BY_SIZE)})")
    if data[0:2] != MAGIC:
        raise WireError("magic", f"bad magic {bytes(data[0:2])!r}")
    if data[2] != VERSION:
        raise WireError("version", f"version {data[2]} (this side speaks {VERSION})")
    kind = data[3]
    if kind not in kinds:
        raise WireError("type", f"type {kind} with {n} bytes")
    (crc,) = _CRC.unpack_from(data, n - 4)
    if _crc32(data[: n - 4]) != crc:
        raise WireError("checksum", "CRC-32 mismatch")
    fields = _BODY[kind].unpack_from(data)
    seq = fields[3]
    if kind == MEASUREMENT:
        return MeasurementPacket(seq, fields[4], ExplicitState(fields[5], fields[6], fields[7], fields[8]),
                                 fields[9], fields[10])
    if kind == COMMAND:
        return CommandPacket(seq, fields[4], fields[5], fields[6])
    if kind == MEASUREMENT_RAW:
        if encoder is None:
            raise WireError("scale", "raw encoder counts received but no encoder scale is configured")
        return MeasurementPacket(seq, fields[4], encoder.state(fields[5], fields[6], fields[7], fields[8]),
                                 fields[9], fields[10])
    if kind == HELLO:
        return Hello(seq, fields[4], ExplicitState(*fields[5:9]), fields[9])
    return Ack(seq, fields[4], fields[5])
