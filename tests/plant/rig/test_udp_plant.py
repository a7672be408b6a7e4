"""UDPPlant against a scripted fake rig: garbage on the link is counted and never crashes the loop."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.safety import PlantFault
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.plant.rig import wire
from cartpole_mj.plant.rig.udp_plant import UDPPlant

TS = 0.001
X = ExplicitState(0.0, 0.0, 0.0, 0.0)


class FakeRig:
    """Answers the HELLO, then for each command sends the scripted datagrams of that step."""

    def __init__(self, script: list[list[bytes]], period: float = TS) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.address = self.sock.getsockname()
        self.script, self.period = script, period
        self.commands: list = []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            data, peer = self.sock.recvfrom(100)
            hello = wire.decode(data)
            self.sock.sendto(wire.encode_ack(hello.seq, self.period, True), peer)
            self.sock.sendto(wire.encode_measurement(0, 0.0, X, 0.0), peer)
            for step in self.script:
                data, _ = self.sock.recvfrom(100)
                self.commands.append(wire.decode(data))
                for d in step:
                    self.sock.sendto(d, peer)
        except (OSError, wire.WireError):
            pass

    def close(self) -> None:
        self.thread.join(3.0)
        self.sock.close()


def meas(seq: int, flags: int = 0) -> bytes:
    return wire.encode_measurement(seq, seq * TS, X._replace(x_c=seq * 1e-4), 0.0, flags)


def plant_for(rig: FakeRig, **kw) -> UDPPlant:
    return UDPPlant(*rig.address, TS, CommandLimits(3.0, 30.0), stale_periods=kw.pop("stale", 20), **kw)


def test_counts_every_kind_of_link_fault():
    script = [
        [b"garbage", meas(1)],                                   # corrupted, then ok
        [meas(1), meas(3)],                                      # duplicate, then a gap (2 lost)
        [meas(2), wire.encode_command(0, 0.0, 0.0, 0), meas(4)],  # out of order, foreign, ok
    ]
    rig = FakeRig(script)
    plant = plant_for(rig)
    assert plant.reset(X).t == 0.0
    seen = [plant.step(0.0, 0.0).t for _ in script]
    plant.close()
    rig.close()
    assert seen == [pytest.approx(s * TS) for s in (1, 3, 4)]
    s = plant.stats.summary()
    assert (s["corrupted"], s["duplicated"], s["lost"], s["out_of_order"], s["foreign"],
            s["skipped_measurements"]) == (1, 1, 1, 1, 1, 0)
    assert [c.seq for c in rig.commands] == [0, 1, 3]  # each command echoes the measurement
    assert s["periods"] == 3 and s["latency_us"]["max"] > 0


def test_a_late_loop_answers_the_newest_measurement():
    rig = FakeRig([[]])
    plant = plant_for(rig)
    plant.reset(X)
    for k in (1, 2, 3):  # the loop is late: three measurements are already queued
        rig.sock.sendto(meas(k), plant._sock.getsockname())
    time.sleep(0.05)
    assert plant.step(0.0, 0.0).t == pytest.approx(3 * TS)
    plant.close()
    rig.close()
    s = plant.stats.summary()
    assert s["skipped_measurements"] == 2 and s["lost"] == 0 and s["deadline_misses"] >= 2


def test_rig_fault_flag_raises_plant_fault_once_enabled():
    rig = FakeRig([[meas(1)], [meas(2, wire.RIG_WATCHDOG)]])
    plant = plant_for(rig)
    plant.reset(X)
    plant.enable()
    plant.step(0.0, 0.0)
    with pytest.raises(PlantFault, match="watchdog"):
        plant.step(0.0, 0.0)
    plant.close()
    rig.close()


def test_silence_raises_stale_plant_fault():
    rig = FakeRig([[]])
    plant = plant_for(rig, stale=5)
    plant.reset(X)
    with pytest.raises(PlantFault, match=r"stale measurement: no packet from the rig .* for 5 periods"):
        plant.step(0.0, 0.0)
    plant.close()
    rig.close()


def test_no_rig_is_a_clear_handshake_error():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there any more
    plant = UDPPlant("127.0.0.1", port, TS, CommandLimits(3.0, 30.0), connect_timeout=0.3)
    with pytest.raises(PlantFault, match=r"unreachable|no answer to HELLO"):
        plant.reset(X)
    plant.close()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.binary(max_size=70), min_size=1, max_size=6))
def test_fuzz_garbage_between_measurements_never_crashes(garbage):
    rig = FakeRig([[*garbage, meas(1)], [meas(2), *garbage]])
    plant = plant_for(rig)
    plant.reset(X)
    got = [plant.step(0.0, 0.0), plant.step(0.0, 0.0)]
    plant.close()
    rig.close()
    assert [m.t for m in got] == [pytest.approx(TS), pytest.approx(2 * TS)]
    s = plant.stats.summary()
    assert s["corrupted"] + s["foreign"] + s["duplicated"] + s["out_of_order"] <= 2 * len(garbage)


def test_raw_encoder_counts_are_scaled():
    import math

    from cartpole_mj.plant.rig.wire import EncoderScale

    raw = wire.encode_measurement_raw(1, TS, 4096, 1000, -4096.0, 0.0, 0.5)
    rig = FakeRig([[raw]])
    scale = EncoderScale(theta_per_count=math.pi / 4096, x_per_count=1e-4, theta_offset=-math.pi)
    plant = plant_for(rig, encoder=scale)
    plant.reset(X)
    m = plant.step(0.0, 0.0)
    plant.close()
    rig.close()
    assert m.x.theta == pytest.approx(0.0) and m.x.x_c == pytest.approx(0.1)
    assert m.x.theta_dot == pytest.approx(-math.pi) and m.force == 0.5
