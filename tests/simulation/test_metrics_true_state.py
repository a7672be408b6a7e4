"""Metrics on hand-built trajectories: entries, time to stabilise, true vs measured state (issue 23)."""

from __future__ import annotations

import math

import numpy as np

from cartpole_mj.simulation.metrics import MetricsAccumulator

TS = 0.01


def _block(mode: list[int], theta: list[float], x_c: list[float] | None = None,
           theta_true: list[float] | None = None,
           x_c_true: list[float] | None = None) -> dict[str, np.ndarray]:
    n = len(mode)
    z = np.zeros(n)
    th = np.array(theta, dtype=float)
    x = np.zeros(n) if x_c is None else np.array(x_c, dtype=float)
    out = {"t": np.arange(n) * TS, "theta": th, "x_c": x, "theta_dot": z, "x_c_dot": z, "v": z,
           "v_bar": z, "force": z, "mode": np.array(mode, dtype=float), "status": z, "x_c_ref": z,
           "theta_wrapped": np.remainder(th + math.pi, 2 * math.pi) - math.pi}
    if theta_true is not None:
        out.update(theta_true=np.array(theta_true, dtype=float),
                   x_c_true=np.array(x if x_c_true is None else x_c_true, dtype=float),
                   theta_dot_true=z, x_c_dot_true=z)
    return out


def _metrics(*blocks: dict[str, np.ndarray], track: float = 1.0) -> dict:
    acc = MetricsAccumulator(track, TS)
    for b in blocks:
        acc.add(b)
    return acc.result()


def test_chatter_counts_every_entry_and_the_time_to_stabilize_is_the_last_one() -> None:
    mode = [0] * 10 + [1, 0, 1, 0, 1] + [1] * 200
    m = _metrics(_block(mode, [0.0] * len(mode)))
    assert m["stabilizer_entries"] == 3 == m["n_switches_to_stabilizer"]
    assert m["switch_time"] == 10 * TS
    assert math.isclose(m["time_to_stabilize"], 14 * TS)
    assert m["stabilized"] and m["stabilized_measured"]


def test_time_to_stabilize_waits_for_the_hold_set() -> None:
    # the stabiliser is active from row 5, but the pendulum is below the horizontal until row 20
    n = 300
    theta = [math.radians(100.0) if k < 20 else 0.0 for k in range(n)]
    m = _metrics(_block([0] * 5 + [1] * (n - 5), theta))
    assert math.isclose(m["time_to_stabilize"], 20 * TS)
    # split into blocks at the last row outside the hold set: the same answer (streamed metrics)
    b = _block([0] * 5 + [1] * (n - 5), theta)
    first = {k: v[:20] for k, v in b.items()}
    rest = {k: v[20:] for k, v in b.items()}
    assert _metrics(first, rest)["time_to_stabilize"] == m["time_to_stabilize"]


def test_no_time_to_stabilize_when_the_run_ends_in_swingup_or_outside_the_hold_set() -> None:
    assert _metrics(_block([0] * 50 + [1] * 50 + [0] * 10, [0.0] * 110))["time_to_stabilize"] is None
    assert _metrics(_block([1] * 100, [0.0] * 99 + [2.0]))["time_to_stabilize"] is None


def test_success_is_decided_on_the_true_state_and_kept_on_the_measured_one() -> None:
    n = 300
    mode = [1] * n
    # the sensors report the upright, the pendulum is really 5 deg off at the end
    m = _metrics(_block(mode, [0.0] * n, theta_true=[0.0] * (n - 1) + [math.radians(5.0)]))
    assert m["stabilized_measured"] and not m["stabilized"] and m["true_state_recorded"]
    # and the other way round: noise makes the measured end look off
    m = _metrics(_block(mode, [0.0] * (n - 1) + [0.1], theta_true=[0.0] * n))
    assert m["stabilized"] and not m["stabilized_measured"]
    # without true-state columns the two are the same
    m = _metrics(_block(mode, [0.0] * n))
    assert m["stabilized"] == m["stabilized_measured"] and not m["true_state_recorded"]


def test_peak_and_end_stop_contact_on_the_true_cart_position() -> None:
    n = 300
    x_meas = [0.0] * n
    x_true = [0.0] * 100 + [1.0] * 3 + [0.0] * (n - 103)
    m = _metrics(_block([1] * n, [0.0] * n, x_c=x_meas, theta_true=[0.0] * n, x_c_true=x_true))
    assert m["end_stop_contacts"] == 1 and m["end_stop_contacts_measured"] == 0
    assert m["max_abs_x_c"] == 1.0 and m["max_abs_x_c_measured"] == 0.0
    assert not m["stabilized"] and m["stabilized_measured"]
    assert math.isclose(m["end_stop_time"], 3 * TS)
