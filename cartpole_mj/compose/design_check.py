"""The design check of a run: can its plant be swung up and caught within its limits?

:func:`design_check` applies :func:`cartpole_mj.design.feasibility.check_plant` to a
:class:`~cartpole_mj.compose.simulate.RunConfig`: the run's *true* plant (in simulation it is known,
whatever the design source), its control period and duration, the swing-up law's pumping bound
(energy pumping: its designed ``a_pump``; any other law: the achievable acceleration), the
stabiliser's delay margin on the design's linearisation (every stabiliser's gains are matched to
``K_LQR``, so they share it) and, for laws handed over through the basin selector, the delay the
gate's basin was estimated with (:data:`cartpole_mj.compose.robust.PRESET_DELAY_MS`).

``cartpole-mj run`` prints the verdict before the run; sweeps print the count of infeasible
scenarios and record ``design_check`` / ``design_check_reason`` in every row; the metrics of a run
hold them too. A run is never refused by the check (the verdict is a statement about the plant, the
run shows what happens).
"""

from __future__ import annotations

import functools
from typing import Any

from cartpole_mj.compose.registry import DEFAULT_SWINGUP_LAW, DesignSpec
from cartpole_mj.core.params import Physical, PlantParams
from cartpole_mj.design.feasibility import DesignVerdict, check_plant, delay_margin

__all__ = ["design_check", "stabilizer_delay_margin"]


@functools.lru_cache(maxsize=256)
def stabilizer_delay_margin(physical: Physical, Q: tuple[float, ...], R: float) -> float:
    """Delay margin [s] of the LQR design on ``physical``
    (:func:`~cartpole_mj.design.feasibility.delay_margin`)."""
    return delay_margin(DesignSpec(physical, Q, R).lqr().K, physical)  # type: ignore[arg-type]


def _pump_bound(config: Any, plant: PlantParams) -> float | None:
    """The energy-pumping law's designed ``a_pump`` for ``config`` on the design plant ``plant``
    (None for the other laws)."""
    if config.swingup_law != "energy-pumping":
        return None
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.design.energy_pumping import energy_pumping_gains

    p = config.plant_params
    own = plant if config.design_source == "plant" else None
    limits = CommandLimits(p.velocity_limit, p.acceleration_limit)
    gains = energy_pumping_gains(config.design.physical, limits, plant.track_half_length, plant=own,
                                 control_period=config.control_period)
    return gains.a_pump


def design_check(config: Any, design_plant: PlantParams, extra_delay: float = 0.0) -> DesignVerdict:
    """The verdict of ``config``'s plant (module docstring).

    ``design_plant``: the plant the swing-up law is designed on
    (:func:`cartpole_mj.compose.simulate.design_plant`); ``extra_delay``: a delay outside the plant
    model [s] (a run's or a sweep row's ``delay_ms``).
    """
    from cartpole_mj.compose.robust import PRESET_DELAY_MS

    basin_gate = config.swingup_law != DEFAULT_SWINGUP_LAW or config.robust
    spec = config.design
    return check_plant(config.plant_params, control_period=config.control_period, extra_delay=extra_delay,
                       a_pump_net=_pump_bound(config, design_plant), duration=config.duration,
                       stabilizer_margin=stabilizer_delay_margin(spec.physical, tuple(spec.Q), float(spec.R)),
                       gate_delay=PRESET_DELAY_MS * 1e-3 if basin_gate else None, law=config.swingup_law,
                       swingup=config.mode != "stabilizer")
