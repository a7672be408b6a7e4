"""The safety envelope on the MuJoCo plant: same rows while nothing trips; every fault ends in a
controlled stop (v_bar ramped to 0 within the deceleration limit) with a message naming the cause."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from cartpole_mj.blocks.safety import (
    STATUS_SAFETY_STOP,
    PlantFault,
    SafetyConfig,
    SafetyEnvelope,
    SafetyError,
)
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import Selector
from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams, SelectorThresholds
from cartpole_mj.core.reference import Schedule
from cartpole_mj.plant.base import Measurement
from cartpole_mj.plant.mujoco_plant import MuJoCoPlant
from cartpole_mj.simulation.loop import run_loop
from tests.doubles import Push, Raises

TS = 0.001
UPRIGHT = ExplicitState(0.05, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ReturnsNaN:
    name: str = "nan"

    def __call__(self, x, x_c_ref):
        return (math.nan if x[1] > 0.02 else 1.0), 0

    def storage(self, x, x_c_ref):
        return 0.0


class FaultyPlant:
    """MuJoCo plant whose measurement ``at`` is replaced by ``fault(meas)`` (or raises it)."""

    def __init__(self, at: int, fault, params: PlantParams | None = None) -> None:
        self.inner = MuJoCoPlant(params, TS)
        self.control_period = TS
        self.limits = self.inner.limits
        self.at, self.fault, self.k = at, fault, 0
        self.sent: list[float] = []
        self.disabled = None

    def reset(self, x0):
        self.k = 0
        return self.inner.reset(x0)

    def step(self, v_bar, v):
        self.sent.append(v_bar)
        meas = self.inner.step(v_bar, v)
        self.k += 1
        if self.k == self.at:
            out = self.fault(meas)
            if isinstance(out, BaseException):
                raise out
            return out
        return meas

    def disable(self, estop=False):
        self.disabled = estop

    def close(self):
        pass


def scheme_with(law, params: PlantParams | None = None) -> ControlScheme:
    p = params or PlantParams()
    plant = MuJoCoPlant(p, TS)
    return ControlScheme(law, law, Selector(SelectorThresholds()), TS, plant.limits, p.l, "stabilizer")


def armed(params: PlantParams | None = None, **kw) -> SafetyEnvelope:
    s = SafetyEnvelope(SafetyConfig.for_plant(params or PlantParams(), TS, **kw))
    s.arm()
    return s


def assert_controlled_stop(cols, params: PlantParams, sent=None):
    vb = cols["v_bar"][:-1]
    stop = (cols["status"][:-1].astype(int) & STATUS_SAFETY_STOP) != 0
    assert stop.any(), "no controlled stop recorded"
    assert np.all(stop[np.argmax(stop):]), "rows after the trip must all be stop rows"
    assert vb[-1] == 0.0
    assert np.all(np.isfinite(vb)) and np.max(np.abs(vb)) <= params.velocity_limit
    dv = np.abs(np.diff(vb if sent is None else np.asarray(sent)))
    assert dv.max() <= params.acceleration_limit * TS * (1 + 1e-9) + 1e-12
    ramp = np.abs(vb[stop])
    assert np.all(np.diff(ramp) <= 1e-15), "the stop ramp must decrease monotonically"


def test_envelope_changes_nothing_when_nothing_trips():
    config = RunConfig(duration=15.0)
    rows = []
    for safety in (None, "on"):
        plant = make_plant(config)
        scheme = make_scheme(config, plant)
        env = None
        if safety:
            env = armed(config.plant_params)
        rows.append(run_loop(plant, scheme, config.x0, config.duration, config.x_ref, safety=env).columns())
        if env is not None:
            assert env.fault is None and env.state == "stopped"
    for name in rows[0]:
        assert np.array_equal(rows[0][name], rows[1][name], equal_nan=True), name


def test_arm_is_required_and_single_use():
    p = PlantParams()
    s = SafetyEnvelope(SafetyConfig.for_plant(p, TS))
    plant = MuJoCoPlant(p, TS)
    with pytest.raises(SafetyError, match="arm"):
        run_loop(plant, scheme_with(Push()), UPRIGHT, 0.01, Schedule(), safety=s)
    s.arm()
    run_loop(plant, scheme_with(Push()), UPRIGHT, 0.01, Schedule(), safety=s)
    with pytest.raises(SafetyError):
        s.arm()


def test_cart_driven_to_the_track_end_brakes_before_the_hard_end():
    p = PlantParams()
    plant = FaultyPlant(at=-1, fault=None, params=p)
    s = armed(p)
    cols = run_loop(plant, scheme_with(Push(), p), UPRIGHT, 10.0, Schedule(), safety=s).columns()
    assert s.fault is not None and s.fault.startswith("soft track limit"), s.fault
    assert_controlled_stop(cols, p, plant.sent)
    assert np.max(cols["x_c"]) < p.track_half_length - 0.02, "stopped before the hard end"
    assert abs(cols["x_c_dot"][-1]) < 0.05 and plant.disabled is False


def test_nan_measurement_stops():
    p = PlantParams()
    plant = FaultyPlant(300, lambda m: Measurement(m.t, m.x._replace(theta=math.nan), m.force), p)
    config = RunConfig(mode="stabilizer", x0=UPRIGHT, duration=2.0)
    s = armed(p)
    cols = run_loop(plant, make_scheme(config, plant), UPRIGHT, 2.0, Schedule(), safety=s).columns()
    assert s.fault == "non-finite measurement: theta = nan"
    assert s.t_fault == pytest.approx(0.3)
    assert_controlled_stop(cols, p, plant.sent)


def test_implausible_jump_stops():
    p = PlantParams()
    plant = FaultyPlant(200, lambda m: Measurement(m.t, m.x._replace(x_c=m.x.x_c + 0.2), m.force), p)
    s = armed(p)
    config = RunConfig(mode="stabilizer", x0=UPRIGHT, duration=1.0)
    cols = run_loop(plant, make_scheme(config, plant), UPRIGHT, 1.0, Schedule(), safety=s).columns()
    assert s.fault.startswith("implausible measurement jump: x_c"), s.fault
    assert_controlled_stop(cols, p, plant.sent)


def test_stale_measurement_time_stops():
    p = PlantParams()
    plant = FaultyPlant(100, lambda m: Measurement(m.t + 0.01, m.x, m.force), p)
    s = armed(p)
    config = RunConfig(mode="stabilizer", x0=UPRIGHT, duration=1.0)
    run_loop(plant, make_scheme(config, plant), UPRIGHT, 1.0, Schedule(), safety=s)
    assert s.fault.startswith("stale measurement"), s.fault


def test_plant_fault_stops_and_the_failed_command_counts():
    p = PlantParams()
    plant = FaultyPlant(250, lambda m: PlantFault("stale measurement: test"), p)
    s = armed(p)
    cols = run_loop(plant, scheme_with(Push(2.0), p), UPRIGHT, 1.0, Schedule(), safety=s).columns()
    assert s.fault == "stale measurement: test"
    assert_controlled_stop(cols, p, plant.sent)


@pytest.mark.parametrize(("law", "message"), [
    (Raises(), "controller raised ZeroDivisionError: bug in the law"),
    (ReturnsNaN(), "non-finite controller output"),
])
def test_controller_failure_stops(law, message):
    p = PlantParams()
    plant = FaultyPlant(-1, None, p)
    s = armed(p)
    cols = run_loop(plant, scheme_with(law, p), UPRIGHT, 2.0, Schedule(), safety=s).columns()
    assert s.fault.startswith(message), s.fault
    assert_controlled_stop(cols, p, plant.sent)
    assert np.max(np.abs(plant.sent)) > 0.1  # it was moving when it failed


def test_ctrl_c_stops():
    p = PlantParams()
    plant = FaultyPlant(150, lambda m: KeyboardInterrupt(), p)
    s = armed(p)
    cols = run_loop(plant, scheme_with(Push(), p), UPRIGHT, 2.0, Schedule(), safety=s).columns()
    assert s.fault == "interrupted (Ctrl-C)"
    assert_controlled_stop(cols, p, plant.sent)


def test_out_of_range_command_from_a_foreign_scheme_is_caught():
    p = PlantParams()
    s = armed(p)
    s.start(0.0, UPRIGHT, 0.0)
    assert s.check_command(UPRIGHT, 0.0, p.velocity_limit * 1.01, 0).startswith("controller output out")
    assert "jumps" in s.check_command(UPRIGHT, 0.0, 0.5, 0)
    assert s.check_command(UPRIGHT, 0.0, p.acceleration_limit * TS, 0) is None


def test_config_errors_name_the_field():
    with pytest.raises(ParameterError, match="soft_margin"):
        SafetyConfig(3.0, 30.0, 1.0, TS, soft_margin=1.0)
    with pytest.raises(ParameterError, match="stale_periods"):
        SafetyConfig(3.0, 30.0, 1.0, TS, stale_periods=0)
