"""The robust scheme preset (issue 10): basin selector + adaptive-target swing-up.

``robust = True`` (``--robust`` on the CLI, ``robust = true`` in specs and configs) builds the same
block diagram as the thesis (Fig. 4.11 / 6.8) with two blocks exchanged:

* the selector is a :class:`~cartpole_mj.blocks.selector.BasinSelector` whose levels come from the basin
  estimate of the chosen stabiliser (:func:`cartpole_mj.compose.basin.estimate_basin`) on the nominal
  SNF, with the actuation delay :data:`PRESET_DELAY_MS` as a stand-in for an unknown, softer inner
  loop: enter at ``certified = margin * level``; leave above ``exit_level`` (the largest level the
  certified runs reach on their way in) once the angle term alone exceeds it too (rates are what
  sensor noise corrupts), and never hold the stabiliser beyond ``theta_max``;
* the swing-up is the thesis law wrapped in :class:`~cartpole_mj.compose.adaptive.AdaptiveSwingUp`
  (adaptive ``Ebar*`` from the energy reached at each pass near the top, bounded; bounded
  excitation from the hanging rest).

The stabiliser is :data:`ROBUST_STABILIZER` (LQR) unless one is named; its gains, the swing-up
gains and the integrator are the thesis's. The estimate is computed once per
design (cached in the process and on disk, :mod:`cartpole_mj.design.design_cache`).
"""

from __future__ import annotations

import contextlib
import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cartpole_mj.analysis.basin import BasinEstimate, estimate_basin
from cartpole_mj.blocks.estimator import (
    StateObserver,
    alpha_beta_gains,
    bias_per_acceleration,
    noise_covariance,
)
from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.blocks.selector import BasinSelector
from cartpole_mj.compose.adaptive import AdaptiveSwingUp, EnergyAdaptation
from cartpole_mj.compose.registry import (
    DEFAULT_STABILIZER,
    DEFAULT_SWINGUP_LAW,
    DesignSpec,
    SwingUpContext,
    build_scheme,
    make_stabilizer,
    make_swingup,
    make_swingup_law,
    stabilizer_system,
)
from cartpole_mj.compose.weak_swingups import weak_swingup_builder
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import (
    ParameterError,
    Physical,
    PlantParams,
    SelectorThresholds,
    SwingUpGains,
    nominal_design_plant,
)
from cartpole_mj.design.design_cache import disk_cached
from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.limits import PlantLimits, plant_limits
from cartpole_mj.design.swingup import max_target_energy

__all__ = ["CHI2_4", "PRESET_DELAY_MS", "ROBUST_STABILIZER", "WEAK_MOTOR", "DriveDesign", "Handover",
           "RobustPreset", "basin_selector_for", "build_law_scheme", "build_robust_scheme",
           "build_swingup_scheme", "catch_acceleration",
           "drive_design", "gate_basin", "gate_limits", "handover_design", "measurement_sigmas",
           "preset_basin",
           "resolve_stabilizer", "robust_selector"]

ROBUST_STABILIZER = "lqr"
"""Stabiliser of the preset unless one is named: the largest certified basin of the three
(``cartpole-mj basin``: on the nominal SNF, 256 samples, seed 10, LQR certifies e'Pe <= 15.5, PID-PBC
and IDA-PBC 1.59, the latter two bounded by their 29.34-deg singularity; docs/notes/robust.md)."""

PRESET_DELAY_MS = 20.0
"""Actuation delay the preset's basin is estimated with [ms]."""


WEAK_MOTOR = 0.0
"""Default of :attr:`RobustPreset.weak_motor` [m/s^2] (docs/notes/handover.md section 5)."""

ACCEL_GRID = 8
"""The basin's acceleration is rounded down to the grid ``2^(k / ACCEL_GRID)`` (steps of 9 %), so
plants with nearly the same motor share one estimate (in the process and on disk)."""

DELAY_GRID_MS = 2.0
"""The basin's delay is rounded up to a multiple of this [ms] (and of the control period)."""


PRESET_TRACK = 1.0
"""Largest distance from the centre [m] within which the preset's basin estimate certifies a catch:
a sample converges only if the cart stays within ``min(track_half_length, PRESET_TRACK)``. A shorter
track shrinks the certified level (measured on the default pendulum: 0.5 m gives 5.03, 1 m 15.5); a
longer rail (the dm_control cart-pole's 1.8 m) keeps the 1-m certificate, whose catches stay within
1 m of the centre."""


BOUNDED_PUMPING = 30.0
"""Default ``RobustPreset.bounded_pumping`` [m/s^2]: every drive whose motor binds (the realistic and
harsh envelopes give at most ~25 m/s^2), capped by what the catch needs (``bounded_catch``)."""


CATCH_BUDGET = 3.0
"""Default ``RobustPreset.catch_budget``: measured equal to ``0`` on the harsh (56/60) and realistic
(80/80, the same rows) samples and better on the held-out harsh one (38/40 against 36/40); the
value was chosen after 0.5 and 2 had been measured on all samples (docs/results/envelopes.md)."""


@dataclass(frozen=True)
class RobustPreset:
    """Settings of the robust preset (the defaults are what ``--robust`` uses)."""

    margin: float = 0.8
    samples: int = 256
    seed: int = 10
    duration: float = 6.0
    delay_ms: float = PRESET_DELAY_MS
    Ebar_star0: float = 2.0
    adaptation: EnergyAdaptation = field(default_factory=EnergyAdaptation)
    estimator: bool = True
    """With sensors that do not give the rates (noise, quantisation, differenced velocities), gate the
    handover on the observer's estimate with the margin of :func:`handover_design` (issue 23); False:
    the selector gates on the measurement as before."""
    residual_theta: float = 5.0
    """Residual angular acceleration [rad/s^2] the observer's model (4.2) misses near the upright
    (cart acceleration lost in the inner loop, delays, friction), as a constant the lag bound is
    computed for; chosen so that the bound matches the measured estimate error (docs/notes/handover.md)."""
    residual_x: float = 1.0
    """Residual cart acceleration [m/s^2] the model ``x_c'' = v`` misses, likewise."""
    estimate_laws: bool = True
    """Give the laws the estimate too, not only the selector (measured on the harsh envelope: 44/60
    against 42/60 with the estimate in the gate alone, median time to stabilise 3.86 s against
    4.10 s; docs/notes/handover.md)."""
    drive_limits: bool = True
    """Design for the drive (issue 23 item 2, docs/notes/handover.md section 5): when the run's plant
    is known (``drive`` of :func:`build_swingup_scheme`) and its motor binds or its loop delay exceeds
    ``delay_ms``, the basin is estimated with the achievable acceleration and the loop delay
    (:func:`gate_limits`), and a motor weaker than ``weak_motor`` swings up by energy pumping within
    what it gives (:func:`drive_design`). False: the preset as before (nominal basin, thesis law)."""
    weak_motor: float = WEAK_MOTOR
    """Achievable acceleration [m/s^2] below which the preset pumps energy instead of the thesis law
    (and at least ``pump_floor``; 0: never)."""
    pump_floor: float = 0.0
    """Achievable acceleration [m/s^2] from which energy pumping is used (below it the thesis law)."""
    bounded_pumping: float = BOUNDED_PUMPING
    """Achievable acceleration [m/s^2] below which the preset swings up by energy pumping for a bounded
    drive (:mod:`cartpole_mj.compose.bounded_swingup`: the equivalent pendulum, the delay led, the
    target and band from the gate; 0: never). Takes precedence over ``weak_motor``. The default (30,
    every drive whose motor binds, capped by ``bounded_catch``) was measured better than the thesis
    law on both harsh samples and equal on the realistic one (docs/results/envelopes.md)."""
    hold_cap: bool = True
    """With ``bounded_pumping``: the stabiliser is entered and held only within ``atan(a_ach / g)``, the
    largest angle at which the drive can hold the pendulum at rest."""
    bounded_catch: bool = True
    """With ``bounded_pumping``: the threshold is at most what the catch needs,
    :func:`catch_acceleration` (a drive that gives the stabiliser's largest command over the entry set
    keeps the thesis law)."""
    stabilizer_guard: bool = True
    """With ``bounded_pumping``: the stabiliser's command within the swing-up's track guard too
    (:class:`~cartpole_mj.compose.bounded_swingup.GuardedStabilizer`)."""
    weak_swingup: str = ""
    """The swing-up on a drive whose motor binds (docs/notes/handover.md section 6): ``""`` the
    preset's (as before), ``"optimal"`` the optimal plan designed within the drive's limits
    (:mod:`cartpole_mj.compose.limited_optimal`; where it is infeasible, the preset's)."""
    force_pumping: float = 0.9
    """With ``bounded_pumping``, on a friction-bound drive (``force_pumping_below``): the pump's level
    is this fraction (the headroom, in (0, 1]) of what the motor's force limit gives in each state,
    (D2) of :mod:`cartpole_mj.controllers.force_limited_pumping` (the pendulum's reaction and the
    rail's friction included), instead of ``0.95 a_ach`` of the worst case (L1); 0: off
    (:mod:`cartpole_mj.compose.force_limited_swingup`). The default (0.9) was measured better on both
    harsh samples (59/60 against 56/60, 38/40 against 36/40) and equal on the realistic one and on a
    new held-out harsh sample (docs/results/envelopes.md)."""
    force_pumping_below: float = 2.5
    """With ``force_pumping``: only on drives where the bounded pump's energy balance (what bang-bang at
    ``0.95 a_ach`` feeds per half swing over what the hinge takes, the smallest over the amplitudes,
    :func:`cartpole_mj.compose.force_limited_swingup.bounded_pump_ratio`) is below this (measured:
    1.3-2.0 on the six friction-bound harsh runs, at least 2.35 elsewhere; docs/results/envelopes.md)."""
    force_pumping_friction: float = 2.0
    """With ``force_pumping``: the fraction of the hinge's loss to the top the pump adds to its target
    (:meth:`~cartpole_mj.controllers.force_limited_pumping.ForceLimitedPumpingSwingUp.friction_to_go`)."""
    catch_budget: float = CATCH_BUDGET
    """With ``bounded_pumping``: aim the pump at the energies the drive can be caught at
    (:mod:`cartpole_mj.design.catch_band`): those whose approaching orbit enters the gate, within the
    selector's largest entry angle, where the stabiliser asks for at most ``catch_budget * a_ach``;
    only where the whole gate's target exceeds the energy the drive can absorb within that angle
    (:func:`cartpole_mj.compose.catch.hold_energy`). 0: the target and band of the whole gate (V4 of
    docs/results/envelopes.md). Default :data:`CATCH_BUDGET`."""
    limited_gate: bool = False
    """Gate the thesis law's handover on the basin estimated with the motor model and the delay
    (:func:`gate_limits`) instead of the nominal one (measured: fewer catches on the harsh envelope,
    docs/notes/handover.md section 5; the design check always uses it)."""


CHI2_4 = 18.4668
"""0.999 quantile of the chi-square distribution with 4 degrees of freedom: the noise part of the
estimate's P-norm error stays below ``sqrt(CHI2_4 lambda_max)`` with probability 0.999 per sample."""


@dataclass(frozen=True)
class Handover:
    """The handover rule of the robust preset with a state estimate (docs/notes/handover.md).

    ``noise_margin + lag_margin`` bounds ``||x_hat - x||_P = sqrt((x_hat - x)' P (x_hat - x))``;
    the selector enters at ``c_enter = min(certified, (sqrt(level) - margin)^2)`` and leaves above
    ``c_exit = (sqrt(exit_level) + margin)^2`` (triangle inequality of the P-norm: an estimate inside
    ``c_enter`` means a true state inside ``level``, below which every sampled start converged; an
    estimate beyond ``c_exit`` means the true state left the exit level the certified runs stay
    inside).
    """

    observer: StateObserver
    noise_margin: float
    lag_margin: float
    c_enter: float
    c_exit: float
    theta_exit: float
    clamped: bool
    """The margin exceeded the radius of ``level``: ``c_enter`` is the floor ``0.1 certified`` and
    the entry is no longer certified against the estimate's error (say so in studies)."""

    @property
    def margin(self) -> float:
        """``noise_margin + lag_margin``."""
        return self.noise_margin + self.lag_margin


def measurement_sigmas(sensors: Any) -> tuple[float, float] | None:
    """``(sigma_theta, sigma_x)`` of the measured positions (noise and quantisation ``q / sqrt(12)``),
    or None when the sensors give the rates exactly (no estimate needed)."""
    if sensors is None or not getattr(sensors, "differentiates", False):
        return None
    s_th = math.hypot(sensors.noise_theta, sensors.resolution_theta / math.sqrt(12.0))
    s_x = math.hypot(sensors.noise_x, sensors.resolution_x / math.sqrt(12.0))
    return s_th, s_x


def _channel(sigma: float, lam: float, period: float) -> tuple[float, float, np.ndarray, np.ndarray]:
    a, b = alpha_beta_gains(sigma, lam * sigma / (period * period) if sigma else 1.0, period)
    return a, b, noise_covariance(a, b, sigma, period), bias_per_acceleration(a, b, period)


@functools.lru_cache(maxsize=64)
def handover_design(P: tuple[tuple[float, ...], ...], level: float, certified: float, exit_level: float,
                    theta_max: float,
                    sigma_theta: float, sigma_x: float, period: float, nominal: Physical,
                    residual_theta: float, residual_x: float) -> Handover:
    """The observer and the gate levels with the smallest margin (docs/notes/handover.md).

    For each pair of tracking indices (``lam = sigma_a T^2 / sigma``, 31 values from 1e-7 to 1 per
    channel) the gains are the steady-state Kalman gains; the noise covariance ``S`` (4 x 4, state
    order ``theta, x_c, theta_dot, x_c_dot``) gives ``noise_margin = sqrt(CHI2_4 lambda_max(S^1/2 P
    S^1/2))``, the lag ``b = residual * bias_per_acceleration`` per channel ``lag_margin =
    ||b_theta||_P + ||b_x||_P``; the pair with the smallest sum is taken.
    """
    Pm = np.array(P, dtype=float)
    lams = np.logspace(-7.0, 0.0, 31)
    th_opts = [_channel(sigma_theta, lam, period) for lam in (lams if sigma_theta else [1.0])]
    x_opts = [_channel(sigma_x, lam, period) for lam in (lams if sigma_x else [1.0])]
    best: tuple[float, float, float, Any, Any] | None = None
    for th in th_opts:
        b_th = np.zeros(4)
        b_th[[0, 2]] = residual_theta * th[3]
        lag_th = math.sqrt(float(b_th @ Pm @ b_th))
        for xo in x_opts:
            S = np.zeros((4, 4))
            S[np.ix_([0, 2], [0, 2])] = th[2]
            S[np.ix_([1, 3], [1, 3])] = xo[2]
            w, U = np.linalg.eigh(S)
            root = U @ np.diag(np.sqrt(np.clip(w, 0.0, None))) @ U.T
            lam_max = float(np.linalg.eigvalsh(root @ Pm @ root)[-1])
            noise = math.sqrt(CHI2_4 * max(lam_max, 0.0))
            b_x = np.zeros(4)
            b_x[[1, 3]] = residual_x * xo[3]
            lag = lag_th + math.sqrt(float(b_x @ Pm @ b_x))
            if best is None or noise + lag < best[0] + best[1]:
                best = (noise, lag, 0.0, th, xo)
    assert best is not None
    noise, lag, _, th, xo = best
    delta = noise + lag
    r_in = math.sqrt(level) - delta
    floor = 0.1 * certified
    clamped = r_in <= 0.0 or r_in * r_in < floor
    c_enter = floor if clamped else min(certified, r_in * r_in)
    c_exit = (math.sqrt(max(exit_level, certified * 1.0000001)) + delta) ** 2
    theta_exit = min(theta_max, math.sqrt(c_exit / Pm[0, 0]))
    obs = StateObserver(float(period), float(nominal.l), float(nominal.g), float(nominal.r1), float(th[0]),
                        float(th[1]), float(xo[0]), float(xo[1]))  # floats: the single-run fast path
    return Handover(obs, float(noise), float(lag), float(c_enter), float(c_exit), float(theta_exit), clamped)


@functools.lru_cache(maxsize=32)
@disk_cached("basin", lambda est: ({}, est.to_dict()), lambda _, d: BasinEstimate.from_dict(d))
def preset_basin(stabilizer: str, nominal: Physical, Q: tuple[float, ...], R: float,
                 velocity_limit: float, acceleration_limit: float,
                 preset: RobustPreset = RobustPreset(), track_half_length: float = 1.0, *,
                 motor: tuple[float, float] | None = None) -> BasinEstimate:
    """The preset's basin estimate of ``stabilizer`` on the nominal SNF (cached per design, in the process
    and on disk: :mod:`cartpole_mj.design.design_cache`); a sample converges only if the cart stays
    inside ``track_half_length`` (the design plant's track). ``motor = (a_motor, tau)``: the SNF's cart
    follows the velocity command through a saturated loop (a weak drive,
    :func:`cartpole_mj.analysis.basin.motor_limited_snf`; given only then, so the other keys stay)."""
    params = nominal_design_plant(nominal, velocity_limit, acceleration_limit, track_half_length)
    law, P = stabilizer_system(stabilizer, DesignSpec(nominal, tuple(Q), R))  # type: ignore[arg-type]
    est = estimate_basin(law, P, name=stabilizer, plant="snf", plant_params=params, nominal=nominal,
                         samples=preset.samples, seed=preset.seed, duration=preset.duration,
                         delay_ms=preset.delay_ms, margin=preset.margin, motor=motor)
    if not math.isfinite(est.exit_level):
        # no sampled start inside the certified level converged: the estimate certifies nothing a
        # selector could enter at (its exit level is undefined). Raised here, so nothing is cached.
        raise DesignError(
            "acceleration_limit",
            f"the basin estimate of the {stabilizer} stabiliser found no converging start inside a "
            f"certifiable level ({est.n_converged} of {est.n_samples} sampled starts converged) with "
            f"acceleration_limit = {acceleration_limit:g} m/s^2 and velocity_limit = {velocity_limit:g} m/s: "
            "these limits are too small for the stabiliser to catch the pendulum, so no basin selector "
            "can hand over to it; raise acceleration_limit (or velocity_limit)")
    return est


def _basin_settings(preset: RobustPreset) -> RobustPreset:
    """``preset`` with only what the basin estimate uses (so that presets differing in the handover's
    estimate share one basin estimate, in the process and on disk)."""
    return RobustPreset(margin=preset.margin, samples=preset.samples, seed=preset.seed,
                        duration=preset.duration, delay_ms=preset.delay_ms)


def robust_selector(estimate: BasinEstimate) -> BasinSelector:
    """The basin selector of an estimate: enter at ``certified``; leave above ``exit_level`` once the
    angle term alone says so (``P_11 theta^2 >= exit_level``: a noise-proof confirmation, the rates
    being what noise corrupts), or at ``theta_max``.

    Noise-free, the runs from the certified set never exceed ``exit_level`` (that is how it is
    measured), so for them the confirmation changes nothing.
    """
    c_exit = max(estimate.exit_level, estimate.level)
    theta_exit = min(estimate.theta_max, math.sqrt(c_exit / estimate.P[0][0]))
    return BasinSelector(estimate.P, estimate.certified, c_exit, estimate.theta_max, theta_exit)


def basin_selector_for(stabilizer: str, spec: DesignSpec, limits: CommandLimits,
                       preset: RobustPreset = RobustPreset(),
                       track_half_length: float = PRESET_TRACK) -> BasinSelector:
    """The preset's basin selector of ``stabilizer`` designed on ``spec`` within ``limits`` and the
    track."""
    est = preset_basin(stabilizer, spec.physical, tuple(spec.Q), float(spec.R), limits.velocity,
                       limits.acceleration, _basin_settings(preset), float(track_half_length))
    return robust_selector(est)


def gate_limits(drive: PlantLimits | None, acceleration: float, control_period: float,
                delay_ms: float = PRESET_DELAY_MS) -> tuple[tuple[float, float] | None, float]:
    """``(motor, delay [ms])`` the preset's basin is estimated with (docs/notes/handover.md section 5).

    Without a drive, or when its motor gives the loop's ``acceleration``: no motor model (the SNF's
    cart follows ``v``) and the preset's stand-in delay, as before. When the motor binds
    (``a_motor < acceleration``): ``motor = (a, tau)``, the SNF's cart behind the saturated velocity
    loop (:func:`cartpole_mj.analysis.basin.motor_limited_snf`) with ``a = a_motor`` ((L1) of
    :mod:`cartpole_mj.design.limits`) rounded down to the grid ``2^(k/8)`` and the loop's ``tau``
    rounded up to 1 ms. The delay: ``T_a + T_m + Ts`` ((L2) without the lag, which the loop model
    holds) rounded up to :data:`DELAY_GRID_MS`, when it exceeds ``delay_ms``. Rounding the motor
    down and the lags up keeps the estimate on the safe side of the plant's own, and lets plants
    with nearly the same drive share one estimate.
    """
    d = float(delay_ms)
    if drive is None:
        return None, d
    motor = None
    if drive.a_motor < acceleration:
        a = 2.0 ** (math.floor(ACCEL_GRID * math.log2(max(drive.a_motor, 1e-3)) + 1e-9) / ACCEL_GRID)
        motor = (a, 1e-3 * math.ceil(drive.tau * 1e3 - 1e-9))
    t_ms = drive.delay * 1e3
    if t_ms > d:
        d = DELAY_GRID_MS * math.ceil(t_ms / DELAY_GRID_MS - 1e-9)
        d = math.ceil(d * 1e-3 / control_period - 1e-9) * control_period * 1e3
    return motor, d


@dataclass(frozen=True)
class DriveDesign:
    """What the preset designs for on a known drive (:func:`drive_design`)."""

    limits: PlantLimits | None
    """The drive's limits ((L1)-(L2)), None without a drive or with ``drive_limits`` off."""
    motor: tuple[float, float] | None
    """``(a_motor, tau)`` of the basin's motor model (:func:`gate_limits`), None: the cart follows ``v``."""
    basin_delay_ms: float
    """Delay the basin is estimated with [ms]."""
    weak: bool
    """The motor gives less than ``weak_motor``: energy pumping within ``a_ach``, the integrator
    saturating ``v`` at ``a_ach`` (what the basin's SNF does)."""
    bounded: bool = False
    """The drive gives less than ``bounded_pumping``: the bounded-drive pumping law
    (:func:`cartpole_mj.compose.bounded_swingup.bounded_swingup_law`), the integrator saturating ``v``
    at ``a_ach`` as with ``weak``."""


def drive_design(drive: PlantParams | None, limits: CommandLimits, control_period: float,
                 preset: RobustPreset = RobustPreset()) -> DriveDesign:
    """The preset's design for the drive of ``drive`` (docs/notes/handover.md section 5)."""
    lim = plant_limits(drive, control_period) if drive is not None and preset.drive_limits else None
    motor, d = gate_limits(lim, limits.acceleration, control_period, preset.delay_ms)
    bounded = lim is not None and lim.a_achievable < min(preset.bounded_pumping, limits.acceleration)
    weak = not bounded and lim is not None and preset.pump_floor <= lim.a_achievable < min(
        preset.weak_motor, limits.acceleration)
    return DriveDesign(lim, motor, d, weak or bounded, bounded)


def gate_basin(stabilizer: str, spec: DesignSpec, limits: CommandLimits, preset: RobustPreset,
               track: float, dd: DriveDesign | None = None) -> BasinEstimate:
    """The basin estimate behind the preset's gate: :func:`preset_basin` on ``spec`` within ``limits``,
    or, with a drive design ``dd`` that binds, with its motor model and delay (:func:`gate_limits`).
    A drive whose limits leave no certifiable level (``DesignError`` of :func:`preset_basin`; the design
    check says so before the run) falls back to the estimate without them."""
    base = _basin_settings(preset)
    if dd is not None and dd.limits is not None and (dd.motor is not None
                                                     or dd.basin_delay_ms != float(preset.delay_ms)):
        try:
            return preset_basin(stabilizer, spec.physical, tuple(spec.Q), float(spec.R), limits.velocity,
                                limits.acceleration, replace(base, delay_ms=dd.basin_delay_ms),
                                float(track), **({"motor": dd.motor} if dd.motor is not None else {}))
        except DesignError:
            pass
    return preset_basin(stabilizer, spec.physical, tuple(spec.Q), float(spec.R), limits.velocity,
                        limits.acceleration, base, float(track))


def catch_acceleration(stabilizer: str, spec: DesignSpec, limits: CommandLimits, preset: RobustPreset,
                       track: float, sensors: Any = None, control_period: float = 0.001) -> float:
    """What the catch needs [m/s^2]: the largest command ``|K x|`` of the stabiliser over the preset's
    entry set ``x' P x <= c_enter``, ``sqrt(c_enter K P^-1 K')`` (``c_enter`` of :func:`handover_design`
    with the run's sensors, else the certified level). A drive that gives less saturates during the
    catch (``RobustPreset.bounded_catch``); inf for a stabiliser without a gain vector ``K``."""
    law = make_stabilizer(stabilizer, spec)
    K = getattr(law, "K", None)
    if K is None:
        return math.inf
    est = gate_basin(stabilizer, spec, limits, preset, track)
    c = est.certified
    sig = measurement_sigmas(sensors) if preset.estimator else None
    if sig is not None:
        c = handover_design(est.P, est.level, est.certified, max(est.exit_level, est.level), est.theta_max,
                            sig[0], sig[1], float(control_period), spec.physical, preset.residual_theta,
                            preset.residual_x).c_enter
    k = np.asarray(K, dtype=float)
    return math.sqrt(c * float(k @ np.linalg.solve(np.asarray(est.P, dtype=float), k)))


def _stabilizer(name: str, spec: DesignSpec, law: Any, dd: DriveDesign, preset: RobustPreset) -> Any:
    """The stabiliser; on a bounded drive with ``preset.stabilizer_guard`` within the swing-up's track
    guard (:class:`~cartpole_mj.compose.bounded_swingup.GuardedStabilizer`)."""
    stab = make_stabilizer(name, spec)
    if dd.bounded and preset.stabilizer_guard:
        from cartpole_mj.compose.bounded_swingup import GuardedStabilizer

        stab = GuardedStabilizer(stab, law.gains)
    if dd.bounded and dd.limits is not None and getattr(law, "name", "") == "force-limited-pumping":
        from cartpole_mj.compose.force_limited_swingup import ClippedStabilizer

        stab = ClippedStabilizer(stab, max(dd.limits.a_achievable, 1e-3))
    return stab


def _hold_cap(selector: BasinSelector, dd: DriveDesign, preset: RobustPreset, g: float) -> BasinSelector:
    """``selector`` with ``theta_max <= atan(a_ach / g)`` on a bounded drive with ``preset.hold_cap``:
    at rest at ``theta`` the cart must accelerate at ``g tan(theta)`` to keep ``theta_ddot <= 0``
    ((4.1) on the equivalent pendulum), so beyond that angle the drive cannot hold the pendulum and a
    stabiliser entered there drives the cart into its end stop (measured, docs/results/envelopes.md)."""
    if not (dd.bounded and dd.limits is not None and preset.hold_cap):
        return selector
    cap = min(selector.theta_max, math.atan(max(dd.limits.a_achievable, 1e-3) / g))
    return replace(selector, theta_max=cap, theta_exit=min(selector.theta_exit, cap))


def resolve_stabilizer(swingup_law: str, scheme: str, stabilizer: str | None, robust: bool = False) -> str:
    """The stabiliser a scheme uses: the one named, else the scheme's thesis stabiliser for the thesis
    law without ``robust``, else the preset's (:data:`ROBUST_STABILIZER`)."""
    if stabilizer:
        return stabilizer
    if swingup_law == DEFAULT_SWINGUP_LAW and not robust:
        if scheme not in DEFAULT_STABILIZER:
            raise ParameterError("scheme", f"unknown scheme {scheme!r}; choose from "
                                 f"{', '.join(DEFAULT_STABILIZER)}")
        return DEFAULT_STABILIZER[scheme]
    return ROBUST_STABILIZER


def build_swingup_scheme(swingup_law: str, scheme: str, stabilizer: str | None, swingup_gains: SwingUpGains,
                         thresholds: SelectorThresholds, spec: DesignSpec, control_period: float,
                         limits: CommandLimits, mode: str = "full", robust: bool = False,
                         x0: ExplicitState | None = None, plant: PlantParams | None = None, *,
                         basin_handover: bool = False, suite_task: str | None = None,
                         preset: RobustPreset = RobustPreset(), sensors: Any = None,
                         design_source: str = "nominal", drive: PlantParams | None = None) -> ControlScheme:
    """The one assembly of a control scheme from a run's description (every entry point calls it:
    ``simulate`` and so ``run``, sweeps, experiments, the rig, and the dm_control adapter).

    * ``thesis`` without ``robust``: the thesis scheme with the thesis selector gates
      (:func:`cartpole_mj.compose.registry.build_scheme`; numbers unchanged), or with
      ``basin_handover`` the thesis law handed over by the stabiliser's basin selector (the suite);
    * ``thesis`` with ``robust``: the robust preset (the adaptive-target wrapper of the thesis law,
      ``Ebar*`` starting at ``preset.Ebar_star0`` clipped to the largest target that keeps (4.11), and the
      basin selector);
    * any other law: built by its registered factory from a
      :class:`~cartpole_mj.compose.registry.SwingUpContext` of the run (``x0``, the design plant
      ``plant``, ``suite_task``, ``design_source``: ``"plant"`` when ``plant`` is the run's own),
      always handed over through the basin selector; ``robust`` adds
      nothing (the adaptive wrapper adapts the thesis law's ``Ebar*`` and applies to it alone).

    The stabiliser is :func:`resolve_stabilizer`'s; the basin selector is :func:`basin_selector_for`
    it, designed on ``spec`` within ``limits``. ``sensors`` (a
    :class:`~cartpole_mj.plant.sensing.SensorSpec`, the sensors the run measures through): the robust
    preset then gates the handover on a state estimate with the margin of :func:`handover_design`
    (``preset.estimator``), when the sensors do not give the rates exactly. ``drive`` (the run's own
    plant, whose force limit, moved mass, rail friction, loop and delays the design check reads): the
    robust preset of the thesis law then designs for its limits (:func:`drive_design`): the basin with
    the achievable acceleration and the loop delay, and on a weak motor energy pumping within it.
    """
    stab_name = resolve_stabilizer(swingup_law, scheme, stabilizer, robust)
    if swingup_law == DEFAULT_SWINGUP_LAW and not robust and not basin_handover:
        return build_scheme(scheme, stab_name, swingup_gains, thresholds, spec, control_period, limits, mode)
    if preset.weak_swingup and robust and swingup_law == DEFAULT_SWINGUP_LAW:
        build = weak_swingup_builder(preset.weak_swingup)  # registered above (compose.laws)
        if drive is not None:
            built = build(drive, scheme, stab_name, spec, control_period, limits, mode, x0, preset, sensors)
            if built is not None:
                return built
    if preset.bounded_catch and preset.bounded_pumping > 0.0 and robust and drive is not None \
            and swingup_law == DEFAULT_SWINGUP_LAW:
        track0 = min(plant.track_half_length, PRESET_TRACK) if plant is not None else PRESET_TRACK
        a_catch = catch_acceleration(stab_name, spec, limits, preset, min(drive.track_half_length, track0),
                                     sensors, control_period)
        preset = replace(preset, bounded_pumping=min(preset.bounded_pumping, a_catch))
    dd = drive_design(drive if robust and swingup_law == DEFAULT_SWINGUP_LAW else None, limits,
                      control_period, preset)
    gate_limits_ = limits  # the bounded-drive law is handed over on the preset's gate of the loop's limits
    if dd.bounded and dd.limits is not None and drive is not None:
        # the bounded-drive law needs the gate: built below, once the handover's entry level is known
        limits = CommandLimits(limits.velocity, min(limits.acceleration, max(dd.limits.a_achievable, 1e-3)))
        law = None
    elif dd.weak and dd.limits is not None and drive is not None:
        # a weak motor: pump energy within what it gives (the integrator saturates v there too, as the
        # basin's SNF does), the law's gains and track guard designed on the drive
        limits = CommandLimits(limits.velocity, min(limits.acceleration, max(dd.limits.a_achievable, 1e-3)))
        ctx = SwingUpContext(scheme, swingup_gains, spec, limits, control_period, x0, drive, suite_task,
                             "plant")
        law = make_swingup_law("energy-pumping", ctx)
    elif swingup_law == DEFAULT_SWINGUP_LAW and robust:
        e0 = min(preset.Ebar_star0, max_target_energy(swingup_gains, spec.physical))
        law: Any = AdaptiveSwingUp(make_swingup(scheme, replace(swingup_gains, Ebar_star=e0), spec),
                                   spec.physical, preset.adaptation)
    elif swingup_law == DEFAULT_SWINGUP_LAW:
        law = make_swingup(scheme, swingup_gains, spec)
    else:
        ctx = SwingUpContext(scheme, swingup_gains, spec, limits, control_period, x0, plant, suite_task,
                             design_source)
        law = make_swingup_law(swingup_law, ctx)
    track = min(plant.track_half_length, PRESET_TRACK) if plant is not None else PRESET_TRACK
    if drive is not None and dd.limits is not None:
        track = min(drive.track_half_length, track)
    est = gate_basin(stab_name, spec, gate_limits_ if dd.bounded else limits, preset, track,
                     dd if preset.limited_gate else None)
    if dd.weak and not dd.bounded and dd.limits is not None:
        # the integrator clips v at a_ach: the SNF cart that follows v within that bound is the model of
        # this loop; the velocity loop's lag counted as a delay ((L2))
        _, d_lag = gate_limits(replace(dd.limits, delay=dd.limits.loop_delay), limits.acceleration,
                               control_period, preset.delay_ms)
        a_q = 2.0 ** (math.floor(ACCEL_GRID * math.log2(max(limits.acceleration, 1e-3)) + 1e-9) / ACCEL_GRID)
        with contextlib.suppress(DesignError):  # no certifiable level: the nominal gate, as before
            est = preset_basin(stab_name, spec.physical, tuple(spec.Q), float(spec.R), limits.velocity, a_q,
                               replace(_basin_settings(preset), delay_ms=d_lag), float(track))
    selector = robust_selector(est)
    sig = measurement_sigmas(sensors) if robust and preset.estimator else None
    if law is None:  # the bounded-drive law, on the gate the selector enters at
        assert drive is not None
        from cartpole_mj.compose.bounded_swingup import bounded_swingup_law

        c_gate = est.certified if sig is None else handover_design(
            est.P, est.level, est.certified, max(est.exit_level, est.level), est.theta_max, sig[0], sig[1],
            float(control_period), spec.physical, preset.residual_theta, preset.residual_x).c_enter
        force = False
        if preset.force_pumping > 0.0:  # a friction-bound drive: the force-limited pump
            from cartpole_mj.compose.force_limited_swingup import (
                force_limited_swingup_law,
                uses_force_pumping,
            )

            force = uses_force_pumping(drive, control_period, preset.force_pumping_below)
        if force:  # its level passes the integrator up to the loop's limit
            law = force_limited_swingup_law(drive, gate_limits_, control_period, est.P, c_gate, spec.physical,
                                            track, preset.force_pumping, preset.force_pumping_friction)
            limits = gate_limits_
        else:
            law = bounded_swingup_law(drive, limits, control_period, est.P, c_gate, spec.physical, track)
        k_stab = getattr(make_stabilizer(stab_name, spec), "K", None)
        if preset.catch_budget > 0.0 and k_stab is not None:  # compose/catch.py
            from cartpole_mj.compose.catch import catch_targeted, catch_theta_max

            a_ach = max(dd.limits.a_achievable, 1e-3)
            law = catch_targeted(law, k_stab, est.P, c_gate,
                                 catch_theta_max(est.theta_max, a_ach, spec.physical.g, preset.hold_cap),
                                 preset.catch_budget * a_ach, a_ach)
    if sig is None:
        selector = _hold_cap(selector, dd, preset, spec.physical.g)
        return ControlScheme(law, _stabilizer(stab_name, spec, law, dd, preset), selector, control_period,
                             limits, spec.physical.l, mode)
    hand = handover_design(est.P, est.level, est.certified, max(est.exit_level, est.level), est.theta_max,
                           sig[0],
                           sig[1], float(control_period), spec.physical, preset.residual_theta,
                           preset.residual_x)
    selector = _hold_cap(BasinSelector(est.P, hand.c_enter, hand.c_exit, est.theta_max, hand.theta_exit),
                         dd, preset, spec.physical.g)
    return ControlScheme(law, _stabilizer(stab_name, spec, law, dd, preset), selector, control_period, limits,
                         spec.physical.l, mode, estimator=hand.observer, estimate_laws=preset.estimate_laws)


def build_robust_scheme(scheme: str, stabilizer: str | None, swingup_gains: SwingUpGains,
                        spec: DesignSpec, control_period: float, limits: CommandLimits,
                        mode: str = "full", preset: RobustPreset = RobustPreset()) -> ControlScheme:
    """The robust preset's scheme of the thesis law: :func:`build_swingup_scheme` with ``robust``."""
    return build_swingup_scheme(DEFAULT_SWINGUP_LAW, scheme, stabilizer, swingup_gains, SelectorThresholds(),
                                spec, control_period, limits, mode, robust=True, preset=preset)


def build_law_scheme(swingup_law: str, scheme: str, stabilizer: str | None, swingup_gains: SwingUpGains,
                     spec: DesignSpec, control_period: float, limits: CommandLimits, mode: str = "full",
                     x0: ExplicitState | None = None, plant: PlantParams | None = None,
                     preset: RobustPreset = RobustPreset()) -> ControlScheme:
    """A registered swing-up law handed over through the basin selector: :func:`build_swingup_scheme`."""
    return build_swingup_scheme(swingup_law, scheme, stabilizer, swingup_gains, SelectorThresholds(), spec,
                                control_period, limits, mode, False, x0, plant, preset=preset)
