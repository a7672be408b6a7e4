"""A local flood (HELLOs, 65-KB datagrams, junk) from a foreign port does not trip a rig session.

The emulator runs in its own process (lockstep: deterministic, no deadline); a thread of this process
sends N = 2000 datagrams from another socket to the emulator's port and to the PC's port while the
session runs (bounded in count; loopback only).
"""

from __future__ import annotations

import socket
import threading

from cartpole_mj.compose.simulate import RunConfig
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.rig import wire
from cartpole_mj.plant.rig.udp_plant import UDPPlant
from cartpole_mj.rig.session import default_safety, run_session
from tests.rig.helpers import ProcessEmulator, limits_of

TS = 0.001
N_FLOOD = 2000


class _Started(UDPPlant):
    """A UDPPlant that says when its handshake is done."""

    def __init__(self, *args, **kw) -> None:
        super().__init__(*args, **kw)
        self.started = threading.Event()

    def reset(self, x0):
        meas = super().reset(x0)
        self.started.set()
        return meas


def _flood(targets: list[tuple[str, int]], start: threading.Event, done: threading.Event,
           sent: list[int]) -> None:
    start.wait(30.0)
    big = b"\xff" * 65000
    hello = wire.encode_hello(7, TS, ExplicitState(0.0, 0.0, 0.0, 0.0))
    junk = (wire.encode_command(1, 0.5, 0.0, wire.CMD_ENABLE)[:-1] + b"\x00")  # a bad CRC, a real size
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        for i in range(N_FLOOD):
            data = (big, big, hello, big, junk)[i % 5]
            try:
                s.sendto(data, targets[i % len(targets)])
                sent[0] += 1
            except OSError:  # a full send buffer: that datagram is lost, like on a real link
                pass
    done.set()


def test_a_local_flood_does_not_trip_the_session():
    config = RunConfig(duration=10.0, mode="stabilizer", x0=ExplicitState(0.05, 0.0, 0.0, 0.0),
                       control_period=TS)
    p: PlantParams = config.plant_params
    emu = ProcessEmulator(p, TS, realtime=False, idle_timeout=0.5)
    plant = _Started(emu.address[0], emu.address[1], TS, limits_of(p), connect_timeout=2.0)
    start, done, sent = threading.Event(), threading.Event(), [0]
    targets = [emu.address]
    flood = threading.Thread(target=_flood, args=(targets, start, done, sent), daemon=True)

    def started_then_flood() -> None:  # after the handshake, also at the PC's own port
        plant.started.wait(30.0)
        targets.append(plant._sock.getsockname())
        start.set()

    helper = threading.Thread(target=started_then_flood, daemon=True)
    helper.start()
    flood.start()
    safety = default_safety(config)
    safety.arm()
    try:
        result = run_session(config, plant, safety)
    finally:
        start.set()
        flood.join(30.0)
        counters = emu.join()
    assert done.is_set() and sent[0] > N_FLOOD // 2, sent
    m = result.metrics
    assert m["safety"]["fault"] is None, m["safety"]["fault"]  # no stale / watchdog stop
    assert m["stabilized"] is True and m["realtime"]["periods"] == 10000
    assert counters is not None and counters["watchdog_trips"] == 0 and counters["sessions"] == 1
    assert counters["flood_dropped"] > 0  # the foreign HELLOs beyond the per-source rate went unparsed


def _session_with_client(emu):
    """Open a lockstep session of ``emu`` (not served by a thread) for a fresh client socket."""
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(2.0)
    client.sendto(wire.encode_hello(5, TS, ExplicitState(0.0, 0.0, 0.0, 0.0)), emu.address)
    pending = None
    for _ in range(20):
        pending = emu._wait_hello(0.1)
        if pending is not None:
            break
    assert pending is not None and emu._accept(*pending)
    assert wire.decode(client.recv(100)).accepted
    assert isinstance(wire.decode(client.recv(100)), wire.MeasurementPacket)
    return client


def test_the_peers_datagrams_never_queue_behind_a_flood():
    """The listening socket's receive buffer full of 65-KB datagrams from a foreign port: the session
    peer's command still arrives (the kernel gives it its own, connected socket)."""
    from cartpole_mj.plant.rig.emulator import RigEmulator

    emu = RigEmulator(PlantParams(), TS)
    emu.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 256 * 1024)
    client = _session_with_client(emu)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as foreign:
            foreign.bind(("127.0.0.1", 0))
            for _ in range(100):  # 6.5 MB: far more than the buffer holds, nothing is read meanwhile
                foreign.sendto(b"\x00" * 65000, emu.address)
            for _ in range(500):  # and small junk into the last slack of the buffer
                foreign.sendto(b"\x00" * 32, emu.address)
        client.sendto(wire.encode_command(0, 0.1, 0.0, wire.CMD_ENABLE), emu.address)
        got = []
        for _ in range(20):
            got += [pkt for pkt, addr in emu._receive(0.05) if isinstance(pkt, wire.CommandPacket)]
            if got:
                break
        assert got and got[0].seq == 0 and got[0].v_bar == 0.1
    finally:
        client.close()
        emu.close()


def test_foreign_hellos_are_rate_limited_before_parsing():
    import math
    import time

    from cartpole_mj.plant.rig.emulator import LISTEN_INTERVAL, SOURCE_BURST, SOURCE_RATE, RigEmulator

    emu = RigEmulator(PlantParams(), TS)
    emu.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    client = _session_with_client(emu)
    hello = wire.encode_hello(9, TS, ExplicitState(0.0, 0.0, 0.0, 0.0))
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as foreign:
            foreign.bind(("127.0.0.1", 0))
            foreign.setblocking(False)
            start = time.monotonic()
            for _ in range(300):
                foreign.sendto(hello, emu.address)
            # until every datagram is taken (answered or dropped), however long a loaded machine takes
            deadline = start + 30.0
            admitted = 0  # parsed and handed on (within the bucket)
            me = foreign.getsockname()
            while admitted + emu.counters["flood_dropped"] < 300 and time.monotonic() < deadline:
                admitted += sum(1 for _, addr in emu._receive(LISTEN_INTERVAL) if addr == me)
            elapsed = time.monotonic() - start
            nacks = 0
            while True:
                try:
                    foreign.recv(100)
                    nacks += 1
                except BlockingIOError:
                    break
    finally:
        client.close()
        emu.close()
    # the bucket's guarantee: at most the burst plus what it refilled while the flood was taken
    allowed = SOURCE_BURST + math.ceil(SOURCE_RATE * elapsed) + 1
    assert nacks == emu.counters["rejected"] <= allowed, (nacks, allowed, elapsed)
    assert admitted + emu.counters["flood_dropped"] == 300, emu.counters
    assert SOURCE_BURST <= admitted <= allowed, (admitted, allowed, elapsed)
