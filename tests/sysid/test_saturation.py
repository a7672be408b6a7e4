"""The check for a drive at its force limit (:mod:`cartpole_mj.sysid.saturation`) and the gentler
excitation it asks for (``excite``'s ``ramp_accel``, :func:`gentler_speed`).

Recordings: ``excite`` on the MuJoCo plant of a PI drive (the ``pi_loop`` drive of
experiments/calibrate_hidden.py: ``ki = 3000``, 12-N limit) at 2 ms, 12 s, exact positions."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.sysid.excite import excite, multisine_reference
from cartpole_mj.sysid.identify import SATURATION_MIN
from cartpole_mj.sysid.saturation import (
    LINEAR_MISFIT,
    Saturation,
    drive_saturation,
    gentler_speed,
    implied_peak,
)

TS = 0.002
PI_DRIVE = PlantParams(m_p=0.22, r1=0.03, r2=0.8, hinge_friction=0.003, rail_friction=0.3, kv=380.0,
                       inner_loop="pi", ki=3000.0, force_limit=12.0)
P_DRIVE = PlantParams(m_p=0.25, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4, kv=420.0)


@cache
def _recording(plant: PlantParams, speed: float = 1.95, accel: float = 8.0) -> tuple[dict, float]:
    """Positions and commands of a 12-s excitation, and the fraction of rows at the force limit."""
    r = excite(PlantParams(), 12.0, TS, nudge=1.0, seed=0, plant=MuJoCoPlant(plant, TS), plateaus=True,
               speed=speed, ramp_accel=accel)
    c = r.trajectory.columns
    at_limit = float(np.mean(np.abs(np.asarray(c["force"])) >= plant.force_limit - 1e-6))
    return {k: np.asarray(c[k]) for k in ("t", "theta", "x_c", "v_bar")}, at_limit


def test_plateau_acceleration_sets_the_ramps_of_the_constant_speed_moves():
    ts = 0.001
    for accel in (8.0, 3.0):
        ref = multisine_reference(20.0, ts, 0.6, 1.0, plateaus=True, ramp_accel=accel)
        x = np.asarray(ref.values)
        part = x[round(8.0 / ts):]  # the moves follow the multisine (0.4 x 20 s)
        a = np.abs(np.diff(part, 2)) / ts**2
        assert a.max() == pytest.approx(accel, rel=1e-6)
    slow = multisine_reference(20.0, ts, 0.6, 1.0, plateaus=True, ramp_accel=3.0).values
    assert slow != multisine_reference(20.0, ts, 0.6, 1.0, plateaus=True).values
    with pytest.raises(ParameterError, match="ramp_accel"):
        multisine_reference(20.0, ts, 0.6, 1.0, plateaus=True, ramp_accel=0.0)


def test_a_pi_drive_at_its_limit_is_flagged_and_a_gentler_excitation_is_not():
    cols, at_limit = _recording(PI_DRIVE)
    assert at_limit > SATURATION_MIN  # the default excitation drives it into its 12-N limit
    check = drive_saturation(cols)
    assert check.saturated(SATURATION_MIN) and check.share >= SATURATION_MIN
    speed = gentler_speed(1.95, check, None)
    assert speed == pytest.approx(0.6 * 1.95)
    gentle, gentle_at_limit = _recording(PI_DRIVE, 1.0, 8.0 * 1.0 / 1.95)
    assert gentle_at_limit == 0.0
    g = drive_saturation(gentle)
    assert not g.saturated(SATURATION_MIN) and g.misfit < LINEAR_MISFIT
    # where it saturated the motion is the limit's: its implied force with the true plant is the limit,
    # with the gentle run's linear start within 15 %
    assert implied_peak(cols, PI_DRIVE) == pytest.approx(12.0, rel=0.01)
    assert implied_peak(cols, g.plant) == pytest.approx(12.0, rel=0.15)


def test_a_p_drive_below_its_limit_is_not_flagged():
    cols, at_limit = _recording(P_DRIVE)
    assert at_limit == 0.0
    check = drive_saturation(cols)
    assert not check.saturated(SATURATION_MIN) and check.force_limit is None
    assert check.misfit < 1e-2 * LINEAR_MISFIT


def test_a_drive_at_its_limit_most_of_the_time_is_flagged_by_the_misfit():
    cols, at_limit = _recording(dataclasses.replace(PI_DRIVE, force_limit=8.0))
    assert at_limit > 0.3
    check = drive_saturation(cols)
    assert check.misfit > LINEAR_MISFIT and check.saturated(SATURATION_MIN)


def test_gentler_speed_aims_the_peak_force_below_the_limit():
    below = Saturation(0.0, None, peak_force=10.0)
    assert gentler_speed(1.0, below, 10.0) == pytest.approx(0.7)  # 0.7 x limit / peak
    assert gentler_speed(1.0, below, 100.0) == 1.0  # never faster
    at = Saturation(0.05, 12.0, peak_force=12.0)
    assert gentler_speed(1.0, at, None) == pytest.approx(0.6)  # a clipped peak says nothing: the fallback
    assert gentler_speed(1.0, Saturation(0.0, None, 12.0, misfit=1.0), 100.0) == pytest.approx(0.6)


@pytest.mark.parametrize("delay", [0.016, 0.02])
def test_a_p_drive_with_a_long_delay_is_not_taken_for_a_saturating_pi_drive(delay):
    # a P drive far below its limit whose PI start fits worse than its P start: the PI start's
    # "saturated" rows are misfit, not a limit (at 16 ms they were 0.87 % of the rows, flagged, and
    # calibrate then fitted a force limit the drive never reached: 14.6 N for 60 N at 1 ms)
    drive = PlantParams(m_p=0.3, r1=0.05, r2=1.0, hinge_friction=0.002, rail_friction=0.25, kv=450.0,
                        actuation_delay=delay)
    cols, at_limit = _recording(drive)
    assert at_limit == 0.0
    check = drive_saturation(cols)
    assert check.share == 0.0 and check.force_limit is None
    assert not check.saturated(SATURATION_MIN)
