"""``simulate()``: one run of a control scheme on a plant, the library call behind ``cartpole-mj run``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from ._math import wrap_angle
from .coords import ExplicitState
from .design.swingup import check_swingup
from .energy import mechanical_energy, new_energy
from .loop import run_loop
from .metrics import run_metrics
from .params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from .plant.base import Plant
from .reference import Schedule
from .safety import SafetyConfig, SafetyEnvelope
from .scheme import FIXED_MODES, ControlScheme
from .schemes import DesignSpec, build_scheme
from .trajectory import Recorder, Trajectory

__all__ = ["PLANTS", "THESIS_X0", "RunConfig", "RunResult", "SimulationError", "make_plant", "simulate"]


class SimulationError(RuntimeError):
    """The plant became numerically invalid during a run (not an input error)."""


THESIS_X0 = ExplicitState(math.pi, 0.0, math.pi / 180.0, 0.0)
"""Initial state of Section 4.3.6: hanging, ``theta_dot(0) = pi/180`` (Assumption 4.1)."""

PLANTS = ("mujoco", "snf")
MAX_DURATION = 3600.0
"""Longest run [s] (a 1-kHz hour is 3.6 M rows, about 0.5 GB of trajectory)."""


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs. Defaults: the thesis's full explicit scheme (Fig. 4.13-4.14) on MuJoCo.

    ``nominal`` is the pendulum the controllers are designed for; by default it is the plant's own
    ``(l, g, r1)`` (no model mismatch). Give it to study mismatch: the plant changes, the gains do not.
    """

    scheme: str = "explicit"
    stabilizer: str | None = None
    mode: str = "full"
    plant: str = "mujoco"
    plant_params: PlantParams = field(default_factory=PlantParams)
    nominal: Physical | None = None
    swingup: SwingUpGains = field(default_factory=SwingUpGains)
    selector: SelectorThresholds = field(default_factory=SelectorThresholds)
    Q: tuple[float, float, float, float] = (1.0, 60.0, 1.0, 12.0)
    R: float = 1.0
    x0: ExplicitState = THESIS_X0
    duration: float = 30.0
    control_period: float = 0.001
    x_ref: Schedule = field(default_factory=Schedule)

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ParameterError("plant", f"must be one of {', '.join(PLANTS)}, got {self.plant!r}")
        if self.mode not in FIXED_MODES:
            raise ParameterError("mode", f"must be one of {', '.join(FIXED_MODES)}, got {self.mode!r}")
        if not (math.isfinite(self.duration) and 0 < self.duration <= MAX_DURATION):
            raise ParameterError("duration", f"must be in (0, {MAX_DURATION:g}] s, got {self.duration!r}")
        if not (math.isfinite(self.control_period) and 1e-5 <= self.control_period <= 0.1):
            raise ParameterError("control_period", f"must be in [1e-05, 0.1] s, got {self.control_period!r}")
        if len(self.x0) != 4 or not all(math.isfinite(float(c)) for c in self.x0):
            raise ParameterError("x0", f"must be 4 finite numbers, got {self.x0!r}")
        object.__setattr__(self, "x0", ExplicitState(*(float(c) for c in self.x0)))
        p = self.plant_params
        for name, value, bound in (("theta0", self.x0.theta, 100.0), ("theta_dot0", self.x0.theta_dot, 100.0),
                                   ("x_c0", self.x0.x_c, p.track_half_length),
                                   ("x_c_dot0", self.x0.x_c_dot, p.velocity_limit)):
            if not abs(value) < bound:
                raise ParameterError(name, f"must satisfy |{name}| < {bound:g}, got {value!r}")
        if not (math.isfinite(self.R) and 1e-6 <= self.R <= 1e6):
            raise ParameterError("R", f"must be in [1e-06, 1e+06], got {self.R!r}")
        if len(self.Q) != 4 or not all(math.isfinite(q) and 0 <= q <= 1e6 for q in self.Q):
            raise ParameterError("Q", f"must be 4 numbers in [0, 1e+06], got {self.Q!r}")
        if self.plant == "mujoco":
            from .plant.mujoco_plant import substeps_for

            substeps_for(self.control_period, self.plant_params.timestep)  # a whole multiple
        if self.x_ref.max_abs() >= self.plant_params.track_half_length:
            raise ParameterError("x_ref", "the reference must stay strictly inside the track "
                                 f"(|x_c*| < {self.plant_params.track_half_length} m)")

    @property
    def design(self) -> DesignSpec:
        """Nominal pendulum and weights the gains are designed for."""
        return DesignSpec(self.nominal or self.plant_params.nominal(), self.Q, self.R)

    def with_(self, **changes: Any) -> RunConfig:
        """A copy with ``changes`` applied (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (stored in trajectory metadata)."""
        out = asdict(self)
        out["x_ref"] = str(self.x_ref)
        out["x0"] = list(self.x0)
        out["nominal"] = asdict(self.design.physical)
        return out


@dataclass
class RunResult:
    """Trajectory, metrics and the scheme object that produced them."""

    trajectory: Trajectory
    metrics: dict[str, Any]
    scheme: ControlScheme


def make_plant(config: RunConfig) -> Plant:
    """The plant object ``config.plant`` names."""
    if config.plant == "mujoco":
        from .plant.mujoco_plant import MuJoCoPlant

        return MuJoCoPlant(config.plant_params, config.control_period)
    from .integrator import CommandLimits
    from .plant.snf import SNFPlant

    p = config.plant_params
    return SNFPlant(p.nominal(), config.control_period, substeps=4,
                    limits=CommandLimits(p.velocity_limit, p.acceleration_limit))


def make_scheme(config: RunConfig, plant: Plant) -> ControlScheme:
    """The scheme of ``config`` with the plant's command limits."""
    return build_scheme(config.scheme, config.stabilizer, config.swingup, config.selector,
                        config.design, config.control_period, plant.limits, config.mode)


def with_energies(columns: dict[str, np.ndarray], scheme: ControlScheme,
                  physical: Physical, kc: float) -> dict[str, np.ndarray]:
    """Add ``theta_wrapped``, ``E`` (4.4), ``Ebar`` (4.5), ``U`` (4.7) and ``Hd`` (nominal l, g)."""
    x = ExplicitState(columns["theta"], columns["x_c"], columns["theta_dot"], columns["x_c_dot"])
    cols = dict(columns)
    cols["theta_wrapped"] = wrap_angle(x.theta)
    cols["E"] = mechanical_energy(x.theta, x.theta_dot, x.x_c_dot, physical.l, physical.g)
    cols["Ebar"] = new_energy(x.theta, x.theta_dot, x.x_c_dot, physical.l, physical.g, kc)
    cols["U"], cols["Hd"] = (np.asarray(a, dtype=float) for a in scheme.storages(x, columns["x_c_ref"]))
    return cols


def simulate(config: RunConfig | None = None, plant: Plant | None = None,
             progress: Callable[[int, int], None] | None = None,
             recorder: Recorder | None = None, safety: SafetyEnvelope | bool | None = None) -> RunResult:
    """Run ``config`` (default: the thesis's full explicit scheme on MuJoCo) and return the result.

    Parameters
    ----------
    config : RunConfig
        The run; defaults to :class:`RunConfig` ``()``.
    plant : Plant, optional
        Use this plant instead of building ``config.plant`` (e.g. a rig emulator).
    progress : callable, optional
        ``progress(k, n)`` callback.
    recorder : Recorder, optional
        Custom recorder (streaming sink). ``Recorder(sink=ParquetTrajectoryWriter(path), keep=False)``
        streams the rows to ``path`` in bounded memory; the metrics then come from the writer and the
        returned trajectory has no columns (read the file with :meth:`Trajectory.load`).
    safety : SafetyEnvelope or bool, optional
        Run inside the safety envelope of the rig path (:mod:`cartpole_mj.safety`); ``True`` builds and
        arms one from the plant's limits. While nothing trips the rows are identical to a run without
        it; its summary goes to ``metrics["safety"]``.
    """
    config = config or RunConfig()
    stream = recorder.sink if recorder is not None and not recorder.keep else None
    if recorder is not None and not recorder.keep and not hasattr(stream, "finish"):
        raise ParameterError("recorder", "simulate() computes metrics from the kept rows or from a "
                             "streaming writer (ParquetTrajectoryWriter); for another streaming-only "
                             "recorder (keep=False) call run_loop() directly")
    if config.mode != "stabilizer":  # Assumption 4.1: the swing-up cannot leave the hanging rest
        ph = config.design.physical
        x0 = config.x0
        check_swingup(config.swingup, ph, x0_energy=float(
            new_energy(x0.theta, x0.theta_dot, x0.x_c_dot, ph.l, ph.g, config.swingup.kc)))
    plant = plant or make_plant(config)
    scheme = make_scheme(config, plant)
    if stream is not None:
        stream.bind(lambda cols: with_energies(cols, scheme, config.design.physical, config.swingup.kc))
    if safety is True:
        safety = SafetyEnvelope(SafetyConfig.for_limits(plant.limits, config.plant_params.track_half_length,
                                                        config.control_period))
        safety.arm()
    elif safety is False:
        safety = None
    wall = time.perf_counter()
    rec = run_loop(plant, scheme, config.x0, config.duration, config.x_ref, recorder, progress,
                   safety=safety)
    wall = time.perf_counter() - wall
    unstable = getattr(plant, "instability", None)
    if unstable is not None and (why := unstable()) is not None:
        raise SimulationError(why)
    if stream is not None:  # the rows went to the writer as they came: metrics from it, none kept
        rec.flush()
        extra = {"wall_time_s": wall, **({"safety": safety.summary()} if safety is not None else {})}
        metrics = stream.finish({"config": config.to_dict(), "wall_time_s": wall}, extra)
        return RunResult(Trajectory({}, stream.meta), metrics, scheme)
    cols = with_energies(rec.columns(), scheme, config.design.physical, config.swingup.kc)
    traj = Trajectory(cols, {"config": config.to_dict(), "wall_time_s": wall})
    metrics = run_metrics(traj)
    metrics["wall_time_s"] = wall
    if safety is not None:
        metrics["safety"] = safety.summary()
    traj.meta["metrics"] = metrics
    return RunResult(traj, metrics, scheme)
