"""Wire format: round trips, typed errors for every malformed datagram, hypothesis fuzzing."""

from __future__ import annotations

import math
import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError
from cartpole_mj.plant.rig import wire
from cartpole_mj.plant.rig.wire import EncoderScale, WireError, decode

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
u32 = st.integers(0, 0xFFFFFFFF)


def test_sizes_are_fixed_and_documented():
    assert wire.SIZES == {wire.HELLO: 56, wire.ACK: 24, wire.MEASUREMENT: 64, wire.MEASUREMENT_RAW: 64,
                          wire.COMMAND: 32}


def test_layout_is_little_endian_with_crc32_trailer():
    pkt = wire.encode_command(0x01020304, 1.5, -2.0, wire.CMD_ENABLE)
    assert pkt[:2] == b"CP" and pkt[2] == wire.VERSION and pkt[3] == wire.COMMAND
    assert pkt[4:8] == bytes([4, 3, 2, 1])
    assert struct.unpack("<d", pkt[8:16])[0] == 1.5
    assert struct.unpack("<I", pkt[-4:])[0] == zlib.crc32(pkt[:-4])


@given(u32, floats, floats, floats, floats, floats, floats, u32)
def test_measurement_round_trip(seq, t, a, b, c, d, f, flags):
    pkt = decode(wire.encode_measurement(seq, t, ExplicitState(a, b, c, d), f, flags))
    assert isinstance(pkt, wire.MeasurementPacket)
    assert pkt.seq == seq and pkt.flags == flags
    for got, want in zip((pkt.t, *pkt.x, pkt.force), (t, a, b, c, d, f), strict=True):
        assert got == want or (math.isnan(got) and math.isnan(want))


@given(u32, floats, floats, u32)
def test_command_round_trip(seq, v_bar, v, flags):
    pkt = decode(wire.encode_command(seq, v_bar, v, flags))
    assert isinstance(pkt, wire.CommandPacket) and pkt.seq == seq and pkt.flags == flags
    assert pkt.v_bar == v_bar or (math.isnan(pkt.v_bar) and math.isnan(v_bar))


def test_hello_ack_round_trip():
    h = decode(wire.encode_hello(7, 0.002, ExplicitState(math.pi, 0.1, 0.2, 0.3)))
    assert isinstance(h, wire.Hello) and h.seq == 7 and h.period == 0.002 and h.x0.x_c == 0.1
    a = decode(wire.encode_ack(7, 0.002, True, lockstep=True))
    assert a.accepted and a.flags & wire.ACK_LOCKSTEP
    r = decode(wire.encode_ack(7, 0.001, False, 1))
    assert not r.accepted and r.reason == "control period not supported"


def test_raw_counts_need_and_use_the_encoder_scale():
    pkt = wire.encode_measurement_raw(3, 0.5, 2048, -1000, 4096.0, 500.0, 1.0)
    with pytest.raises(WireError) as err:
        decode(pkt)
    assert err.value.kind == "scale"
    scale = EncoderScale(theta_per_count=2 * math.pi / 4096, x_per_count=1e-5, theta_offset=math.pi)
    m = decode(pkt, scale)
    assert m.x.theta == pytest.approx(2 * math.pi) and m.x.x_c == pytest.approx(-0.01)
    assert m.x.theta_dot == pytest.approx(2 * math.pi) and m.x.x_c_dot == pytest.approx(0.005)
    with pytest.raises(ParameterError, match="x_per_count"):
        EncoderScale(1.0, 0.0)


@pytest.mark.parametrize(("mutate", "kind"), [
    (lambda p: p[:-1], "length"),
    (lambda p: p + b"\0", "length"),
    (lambda p: b"XX" + p[2:], "magic"),
    (lambda p: p[:2] + bytes([9]) + p[3:], "version"),
    (lambda p: p[:3] + bytes([wire.COMMAND]) + p[4:], "type"),
    (lambda p: p[:20] + bytes([p[20] ^ 0x10]) + p[21:], "checksum"),
])
def test_malformed_measurement_raises_typed_error(mutate, kind):
    pkt = wire.encode_measurement(1, 0.0, ExplicitState(0.0, 0.0, 0.0, 0.0), 0.0)
    with pytest.raises(WireError) as err:
        decode(mutate(pkt))
    assert err.value.kind == kind


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=80))
def test_fuzz_arbitrary_bytes_never_crash(data):
    try:
        decode(data)
    except WireError as exc:
        assert exc.kind in ("length", "magic", "version", "type", "checksum", "scale")


@settings(max_examples=1000, deadline=None)
@given(st.sampled_from([wire.encode_measurement(5, 0.1, ExplicitState(1.0, 0.2, 0.3, 0.4), 2.0, 1),
                        wire.encode_command(5, 0.5, 1.0, 1),
                        wire.encode_hello(1, 0.001, ExplicitState(0.0, 0.0, 0.0, 0.0)),
                        wire.encode_ack(1, 0.001, True)]),
       st.data())
def test_fuzz_any_single_byte_change_is_rejected(pkt, data):
    i = data.draw(st.integers(0, len(pkt) - 1))
    x = data.draw(st.integers(1, 255))
    bad = pkt[:i] + bytes([pkt[i] ^ x]) + pkt[i + 1:]
    with pytest.raises(WireError):
        decode(bad)


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=64), st.sampled_from(sorted(set(wire.SIZES.values()))))
def test_fuzz_well_framed_garbage(payload, size):
    body = (b"CP" + bytes([wire.VERSION]) + payload)[: size - 4].ljust(size - 4, b"\0")
    data = body + struct.pack("<I", zlib.crc32(body))  # valid checksum, any content
    try:
        pkt = decode(data)
    except WireError as exc:  # wrong type byte for the size, or raw counts without a scale
        assert exc.kind in ("type", "scale")
    else:
        assert isinstance(pkt, wire.Hello | wire.Ack | wire.MeasurementPacket | wire.CommandPacket)
