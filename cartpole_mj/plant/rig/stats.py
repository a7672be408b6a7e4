"""Real-time accounting of a rig run: latency, period jitter, deadline misses, packet faults.

:class:`LinkStats` is filled by :class:`~cartpole_mj.plant.rig.udp_plant.UDPPlant` with a few integer
operations per period (timestamps in ``time.perf_counter_ns`` nanoseconds, appended to ``array``
buffers); :meth:`LinkStats.summary` turns them into the JSON block of the run summary.

Definitions
-----------
latency
    From the return of the ``recv`` that delivered measurement ``k`` to the ``send`` of the command
    answering it (PC side: decode, safety checks, scheme, encode).
period jitter
    Deviation of the PC-side arrival interval of consecutive accepted measurements from ``Ts``
    (intervals spanning lost packets are divided by the number of periods they span).
deadline miss
    A measurement answered later than ``deadline`` (default ``Ts``) after its arrival, or never
    answered because a newer one had already arrived (``skipped``), or flagged by the rig as
    answered too late for its next tick (``rig_late_commands``).
lost / duplicated / out_of_order / corrupted
    Gaps in the measurement sequence numbers, repeats of the last one, older ones, datagrams that
    fail :func:`~cartpole_mj.plant.rig.wire.decode` (length, magic, version, type, checksum);
    ``foreign`` counts well-formed packets of the wrong type.
"""

from __future__ import annotations

from array import array
from typing import Any

import numpy as np

__all__ = ["LinkStats"]


class LinkStats:
    """Counters and per-period timestamps of one session (see module docstring)."""

    __slots__ = ("control_period", "corrupted", "deadline", "duplicated", "foreign", "latency_ns",
                 "lost", "out_of_order", "recv_ns", "rig_late_commands", "rig_t", "skipped", "spans")

    def __init__(self, control_period: float, deadline: float | None = None) -> None:
        self.control_period = control_period
        self.deadline = control_period if deadline is None else deadline
        self.latency_ns = array("q")
        self.recv_ns = array("q")
        self.spans = array("l")
        self.rig_t = array("d")
        self.lost = self.duplicated = self.out_of_order = self.corrupted = self.foreign = 0
        self.skipped = self.rig_late_commands = 0

    @property
    def periods(self) -> int:
        """Commands sent."""
        return len(self.latency_ns)

    def latencies_us(self) -> np.ndarray:
        """Per-period latency measurement -> command [us]."""
        return np.frombuffer(self.latency_ns, dtype=np.int64).astype(float) / 1e3

    def summary(self) -> dict[str, Any]:
        """JSON-serialisable statistics (times in microseconds)."""
        lat = self.latencies_us()
        ts_us = self.control_period * 1e6
        recv = np.frombuffer(self.recv_ns, dtype=np.int64).astype(float) / 1e3
        spans = np.frombuffer(self.spans, dtype=np.int64)[1:]
        jit = np.diff(recv) / np.maximum(spans, 1) - ts_us if recv.size > 1 else np.zeros(0)
        late = int(np.count_nonzero(lat > self.deadline * 1e6))
        misses = late + self.skipped + self.rig_late_commands
        answered = max(lat.size, 1)

        def pct(a: np.ndarray, q: float) -> float | None:
            return float(np.percentile(a, q)) if a.size else None

        return {
            "control_period_us": ts_us,
            "periods": int(lat.size),
            "latency_us": {"p50": pct(lat, 50), "p99": pct(lat, 99), "max": pct(lat, 100),
                           "mean": float(lat.mean()) if lat.size else None},
            "period_jitter_us": {"std": float(jit.std()) if jit.size else None,
                                 "p99_abs": pct(np.abs(jit), 99), "max_abs": pct(np.abs(jit), 100)},
            "deadline_us": self.deadline * 1e6,
            "deadline_misses": misses,
            "deadline_miss_rate": misses / (answered + self.skipped),
            "late_commands": late,
            "skipped_measurements": self.skipped,
            "rig_late_commands": self.rig_late_commands,
            "lost": self.lost,
            "duplicated": self.duplicated,
            "out_of_order": self.out_of_order,
            "corrupted": self.corrupted,
            "foreign": self.foreign,
        }

    def lines(self) -> list[str]:
        """Human-readable summary."""
        s = self.summary()
        lat, jit = s["latency_us"], s["period_jitter_us"]

        def f(value: float | None) -> str:
            return "n/a" if value is None else f"{value:.1f}"

        return [
            f"real time: {s['periods']} periods at {s['control_period_us']:.0f} us",
            f"  latency meas->cmd [us]: p50 {f(lat['p50'])}  p99 {f(lat['p99'])}  max {f(lat['max'])}",
            f"  period jitter [us]: std {f(jit['std'])}  p99 |.| {f(jit['p99_abs'])}  "
            f"max |.| {f(jit['max_abs'])}",
            f"  deadline misses: {s['deadline_misses']} ({100 * s['deadline_miss_rate']:.3f} %; late "
            f"{s['late_commands']}, skipped {s['skipped_measurements']}, "
            f"rig-flagged {s['rig_late_commands']})",
            f"  packets: lost {s['lost']}  duplicated {s['duplicated']}  out-of-order {s['out_of_order']}  "
            f"corrupted {s['corrupted']}  foreign {s['foreign']}",
        ]
