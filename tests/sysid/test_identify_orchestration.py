"""The search orchestration of ``identify`` (issue 22 item 2, "Fast"): which fits run to the end.

The loop structure that the data reject on the delay scan's windows is not fitted on every window
(:data:`~cartpole_mj.sysid.identify.STRUCTURE_SCAN_RATIO`), and a fit that only competes stops once it
is decided to end behind (:func:`~cartpole_mj.sysid.identify._decided_behind`).
"""

from __future__ import annotations

import pytest

from cartpole_mj.sysid import identify as ident
from cartpole_mj.sysid.identify import _decided_behind, identify, split_recording


def test_decided_behind_needs_an_excess_larger_than_the_evaluations_left_times_the_largest_drop() -> None:
    # 100 above the reference, drops 90 and 10: 2 evaluations left at the fastest rate could still
    # take 180, so not decided
    assert not _decided_behind([200.0, 110.0, 100.0], 2, 0.0, 0.0)
    # 1 left: at most 90 more; 100 is behind
    assert _decided_behind([200.0, 110.0, 100.0], 1, 0.0, 0.0)
    # the margin counts: 100 <= 20 + 1 x 90, not decided
    assert not _decided_behind([200.0, 110.0, 100.0], 1, 0.0, 20.0)
    # ahead of the reference: never decided behind
    assert not _decided_behind([200.0, 110.0, 100.0], 0, 150.0, 0.0)
    # one cost (the start's only): no drop known yet
    assert not _decided_behind([1e9], 0, 0.0, 0.0)
    # a rise counts as no drop
    assert _decided_behind([100.0, 120.0], 1, 0.0, 0.0)
    # the largest drop so far counts, not the last (0 after a rejected step): 1 left x 90 >= 80
    assert not _decided_behind([200.0, 110.0, 110.0, 80.0], 1, 0.0, 0.0)
    assert _decided_behind([200.0, 110.0, 110.0, 80.0], 0, 0.0, 0.0)


def test_decided_behind_is_off_with_stop_early_false(monkeypatch) -> None:
    monkeypatch.setattr(ident, "STOP_EARLY", False)
    assert not _decided_behind([200.0, 110.0, 100.0], 0, 0.0, 0.0)


WINDOW = 0.15
"""The fitting window [s]: the fit's head (the first 75 %, :func:`split_recording`) of the 1.3-s
recording holds 6 windows, one more than the delay scan's :data:`~cartpole_mj.sysid.identify.SCAN_WINDOWS`
(the property needs more windows than the scan's; 2.5 s and 0.25-s windows cost 1.5 x the CPU)."""


@pytest.fixture(scope="module")
def pi_drive() -> dict:
    from tests.sysid.test_identify_pi import HIDDEN_PI_PLANTS, pi_recording

    return pi_recording(HIDDEN_PI_PLANTS["fast_integral"], 1.3, 0.001, plateaus=False)


def test_a_structure_rejected_on_the_scan_windows_is_not_fitted_on_every_window(monkeypatch,
                                                                                 pi_drive) -> None:
    """A PI drive from a P base, the PI structure searched first (``PI_LINEAR_RATIO`` large), the P
    structure forced to be tried too (``PI_TRY_RATIO`` 0) and rejected by its scan
    (``STRUCTURE_SCAN_RATIO`` 0: any RSS is above it): no P fit on every window (no P candidate with
    more windows than the scan's, no P fit stage), the output says so, the PI structure is kept. (The
    ratio's own value is measured on the hidden plants: experiments/bench_identify.py.)"""
    monkeypatch.setattr(ident, "PI_TRY_RATIO", 0.0)
    monkeypatch.setattr(ident, "PI_LINEAR_RATIO", 1e9)
    monkeypatch.setattr(ident, "STRUCTURE_SCAN_RATIO", 0.0)
    head, _ = split_recording(pi_drive)
    res = identify([head], None, window=WINDOW, max_delay=0.001, max_nfev=6, nthread=1)
    other = res.structure["other_loop"]
    assert res.params.inner_loop == "pi" and other["loop"] == "p"
    assert other["fitted_on_every_window"] is False and other["scan_rss"] > 0.0
    p_rows = [c for c in res.structure["candidates"] if c["inner_loop"] == "p"]
    pi_rows = [c for c in res.structure["candidates"] if c["inner_loop"] == "pi"]
    scan_windows = min(c["windows"] for c in pi_rows)
    assert p_rows and all(c["windows"] == scan_windows for c in p_rows)
    assert max(c["windows"] for c in pi_rows) == res.windows > scan_windows
    assert "delay scan (P)" in res.timing and "fit (P)" not in res.timing


@pytest.mark.slow
def test_a_structure_close_on_the_scan_windows_is_fitted_on_every_window(monkeypatch, pi_drive) -> None:
    """The same with a ratio no scan exceeds: the P structure is fitted on every window too and the
    BIC decides (PI kept: the drive is PI). Slow (both structures fitted on every window: about 15 s
    of CPU; the CI version is the test above, the path that skips)."""
    monkeypatch.setattr(ident, "PI_TRY_RATIO", 0.0)
    monkeypatch.setattr(ident, "PI_LINEAR_RATIO", 1e9)
    monkeypatch.setattr(ident, "STRUCTURE_SCAN_RATIO", 1e9)
    head, _ = split_recording(pi_drive)
    res = identify([head], None, window=WINDOW, max_delay=0.001, max_nfev=6, nthread=1)
    assert res.structure["other_loop"]["fitted_on_every_window"] is True
    assert any(c["inner_loop"] == "p" and c["windows"] == res.windows for c in res.structure["candidates"])
    assert "fit (P)" in res.timing and res.params.inner_loop == "pi"
