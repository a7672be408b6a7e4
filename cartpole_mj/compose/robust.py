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

import functools
import math
from dataclasses import dataclass, field
from typing import Any

from cartpole_mj.analysis.basin import BasinEstimate, estimate_basin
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
from cartpole_mj.design.swingup import max_target_energy

__all__ = ["PRESET_DELAY_MS", "ROBUST_STABILIZER", "RobustPreset", "basin_selector_for",
           "build_law_scheme", "build_robust_scheme", "build_swingup_scheme", "preset_basin",
           "resolve_stabilizer",
           "robust_selector"]

ROBUST_STABILIZER = "lqr"
"""Stabiliser of the preset unless one is named: the largest certified basin of the three
(``cartpole-mj basin``: on the nominal SNF, 256 samples, seed 10, LQR certifies e'Pe <= 15.5, PID-PBC
and IDA-PBC 1.59, the latter two bounded by their 29.34-deg singularity; docs/notes/robust.md)."""

PRESET_DELAY_MS = 20.0
"""Actuation delay the preset's basin is estimated with [ms]."""


PRESET_TRACK = 1.0
"""Largest distance from the centre [m] within which the preset's basin estimate certifies a catch:
a sample converges only if the cart stays within ``min(track_half_length, PRESET_TRACK)``. A shorter
track shrinks the certified level (measured on the default pendulum: 0.5 m gives 5.03, 1 m 15.5); a
longer rail (the dm_control cart-pole's 1.8 m) keeps the 1-m certificate, whose catches stay within
1 m of the centre."""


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


@functools.lru_cache(maxsize=32)
@disk_cached("basin", lambda est: ({}, est.to_dict()), lambda _, d: BasinEstimate.from_dict(d))
def preset_basin(stabilizer: str, nominal: Physical, Q: tuple[float, ...], R: float,
                 velocity_limit: float, acceleration_limit: float,
                 preset: RobustPreset = RobustPreset(), track_half_length: float = 1.0) -> BasinEstimate:
    """The preset's basin estimate of ``stabilizer`` on the nominal SNF (cached per design, in the process
    and on disk: :mod:`cartpole_mj.design.design_cache`); a sample converges only if the cart stays
    inside ``track_half_length`` (the design plant's track)."""
    params = nominal_design_plant(nominal, velocity_limit, acceleration_limit, track_half_length)
    law, P = stabilizer_system(stabilizer, DesignSpec(nominal, tuple(Q), R))  # type: ignore[arg-type]
    est = estimate_basin(law, P, name=stabilizer, plant="snf", plant_params=params, nominal=nominal,
                         samples=preset.samples, seed=preset.seed, duration=preset.duration,
                         delay_ms=preset.delay_ms, margin=preset.margin)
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
                       limits.acceleration, preset, float(track_half_length))
    return robust_selector(est)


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
                         preset: RobustPreset = RobustPreset(),
                         design_source: str = "nominal") -> ControlScheme:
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
    it, designed on ``spec`` within ``limits``.
    """
    from dataclasses import replace

    stab_name = resolve_stabilizer(swingup_law, scheme, stabilizer, robust)
    if swingup_law == DEFAULT_SWINGUP_LAW and not robust and not basin_handover:
        return build_scheme(scheme, stab_name, swingup_gains, thresholds, spec, control_period, limits, mode)
    if swingup_law == DEFAULT_SWINGUP_LAW and robust:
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
    selector = basin_selector_for(stab_name, spec, limits, preset, track)
    return ControlScheme(law, make_stabilizer(stab_name, spec), selector, control_period, limits,
                         spec.physical.l, mode)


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
