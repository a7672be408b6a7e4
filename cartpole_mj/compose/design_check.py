"""The design check of a run: can its plant be swung up and caught within its limits?

:func:`design_check` applies :func:`cartpole_mj.design.feasibility.check_plant` to a
:class:`~cartpole_mj.compose.simulate.RunConfig`: the run's *true* plant (in simulation it is known,
whatever the design source), its control period and duration, the swing-up law's pumping bound
(energy pumping: its designed ``a_pump``; any other law: the achievable acceleration), the
stabiliser's delay margin on the design's linearisation (every stabiliser's gains are matched to
``K_LQR``, so they share it) and, for laws handed over through the basin selector, the delay the
gate's basin was estimated with (:data:`cartpole_mj.compose.robust.PRESET_DELAY_MS`).

For the robust preset on a MuJoCo plant a fourth condition (:func:`_catch`, issue 23 item 2): the
gate's basin estimated with the drive's saturated velocity loop and delay
(:func:`cartpole_mj.compose.robust.gate_limits`) must certify a level (else ``infeasible``: nothing
the swing-up brings up can be handed over), and with noisy sensors the state estimate's error bound
must not fill its radius (else a ``warning``: the entry is not certified; docs/notes/handover.md
section 5). The check reads the default :class:`~cartpole_mj.compose.robust.RobustPreset` (a run
does not carry another); were its ``weak_motor`` above the drive's ``a_ach`` (it is 0), the pumping
bound would be energy pumping's within ``a_ach``.

``cartpole-mj run`` prints the verdict before the run; sweeps print the count of infeasible
scenarios and record ``design_check`` / ``design_check_reason`` in every row; the metrics of a run
hold them too. A run is never refused by the check (the verdict is a statement about the plant, the
run shows what happens).
"""

from __future__ import annotations

import functools
from dataclasses import replace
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


def _drive(config: Any) -> Any:
    """The robust preset's design for ``config``'s drive
    (:func:`cartpole_mj.compose.robust.drive_design`), None when the preset does not run on it."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.robust import drive_design

    if not (config.robust and config.swingup_law == DEFAULT_SWINGUP_LAW and config.plant == "mujoco"):
        return None
    p = config.plant_params
    return drive_design(p, CommandLimits(p.velocity_limit, p.acceleration_limit), config.control_period)


def _pump_bound(config: Any, plant: PlantParams, drive: Any = None) -> float | None:
    """The energy-pumping law's designed ``a_pump`` for ``config`` on the design plant ``plant``
    (the robust preset on a weak motor: on the drive, within its achievable acceleration; None for the
    other laws)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.design.energy_pumping import energy_pumping_gains

    p = config.plant_params
    if drive is not None and drive.weak:
        limits = CommandLimits(p.velocity_limit, min(p.acceleration_limit, drive.limits.a_achievable))
        return energy_pumping_gains(config.design.physical, limits, p.track_half_length, plant=p,
                                    control_period=config.control_period).a_pump
    if config.swingup_law != "energy-pumping":
        return None
    own = plant if config.design_source == "plant" else None
    limits = CommandLimits(p.velocity_limit, p.acceleration_limit)
    gains = energy_pumping_gains(config.design.physical, limits, plant.track_half_length, plant=own,
                                 control_period=config.control_period)
    return gains.a_pump


def design_check(config: Any, design_plant: PlantParams, extra_delay: float = 0.0,
                 sensors: Any = None) -> DesignVerdict:
    """The verdict of ``config``'s plant (module docstring).

    ``design_plant``: the plant the swing-up law is designed on
    (:func:`cartpole_mj.compose.simulate.design_plant`); ``extra_delay``: a delay outside the plant
    model [s] (a run's or a sweep row's ``delay_ms``); ``sensors``: the run's
    :class:`~cartpole_mj.plant.sensing.SensorSpec` (the robust preset's gate then accounts for the
    state estimate's error bound, condition 4).
    """
    from cartpole_mj.compose.robust import PRESET_DELAY_MS

    basin_gate = config.swingup_law != DEFAULT_SWINGUP_LAW or config.robust
    spec = config.design
    drive = _drive(config)
    gate_ms = drive.basin_delay_ms if drive is not None else PRESET_DELAY_MS
    law = config.swingup_law if drive is None or not drive.weak else "energy pumping (weak motor)"
    verdict = check_plant(config.plant_params, control_period=config.control_period, extra_delay=extra_delay,
                          a_pump_net=_pump_bound(config, design_plant, drive), duration=config.duration,
                          stabilizer_margin=stabilizer_delay_margin(spec.physical, tuple(spec.Q),
                                                                    float(spec.R)),
                          gate_delay=gate_ms * 1e-3 if basin_gate else None, law=law,
                          swingup=config.mode != "stabilizer")
    if drive is None or not verdict.ok or drive.limits is None or config.mode == "stabilizer":
        return verdict
    verdict = _force_balance(config, verdict)
    if not verdict.ok:
        return verdict
    return _catch(config, drive, verdict, sensors)


def _force_balance(config: Any, verdict: DesignVerdict) -> DesignVerdict:
    """Condition 2 with the force limit (:func:`cartpole_mj.design.force_limited_pumping.pumping_balance`):
    at every swing amplitude the swing-up crosses, the best energy input of the motor's force limit
    (bang-bang at the acceleration it gives in each state, the pendulum's reaction and the rail's
    friction included) must exceed the hinge's loss, else the energy stalls there whatever the law
    (infeasible, with the amplitude and both numbers). The smallest ratio is recorded
    (``force_pump_ratio``)."""
    import math

    from cartpole_mj.design.force_limited_pumping import pumping_balance

    b = pumping_balance(config.plant_params)
    nums = dict(verdict.numbers, force_pump_ratio=b.ratio if math.isfinite(b.ratio) else 1e9)
    if b.ratio > 1.0:
        return DesignVerdict(verdict.level, verdict.reason, nums)
    return DesignVerdict("infeasible", (
        f"the drive cannot pump the energy against the hinge's friction: at a swing amplitude of "
        f"{math.degrees(b.amplitude):.0f} deg from the bottom the force limit "
        f"{config.plant_params.force_limit:.3g} N gains at most {b.gain:.3g} J/kg per half swing (bang-bang "
        f"at the acceleration it gives in each state, the pendulum's reaction and the rail's friction "
        f"{config.plant_params.rail_friction:.3g} N included), the hinge takes {b.loss:.3g} J/kg"), nums)


def _catch(config: Any, drive: Any, verdict: DesignVerdict, sensors: Any = None) -> DesignVerdict:
    """Condition 4 of the robust preset on a known drive: the gate's basin, estimated with the
    achievable acceleration and the loop delay (:func:`cartpole_mj.compose.robust.gate_limits`), must
    certify a level; else nothing the swing-up brings up can be handed over (infeasible, with the
    reason). The certified level is recorded (``gate_level``). With noisy sensors the handover's
    entry level (:func:`cartpole_mj.compose.robust.handover_design`) is recorded too (``gate_enter``);
    when the estimate's error bound fills the basin's radius (``Handover.clamped``) the verdict is a
    warning with that reason: the entry is not certified and catches are left to chance.)"""
    from cartpole_mj.compose.robust import (
        PRESET_TRACK,
        RobustPreset,
        _basin_settings,
        handover_design,
        measurement_sigmas,
        preset_basin,
        resolve_stabilizer,
    )
    from cartpole_mj.design.errors import DesignError

    p = config.plant_params
    spec = config.design
    stab = resolve_stabilizer(config.swingup_law, config.scheme, config.stabilizer, True)
    settings = replace(_basin_settings(RobustPreset()), delay_ms=drive.basin_delay_ms)
    a_gate = drive.motor[0] if drive.motor is not None else p.acceleration_limit
    nums = dict(verdict.numbers, gate_acceleration=a_gate, gate_delay_ms=drive.basin_delay_ms)
    try:
        est = preset_basin(stab, spec.physical, tuple(spec.Q), float(spec.R), p.velocity_limit,
                           p.acceleration_limit, settings, float(min(p.track_half_length, PRESET_TRACK)),
                           **({"motor": drive.motor} if drive.motor is not None else {}))
    except DesignError:
        return DesignVerdict("infeasible", (
            f"the {stab} stabiliser cannot catch the pendulum within the drive's limits: with the "
            f"motor's acceleration {a_gate:.3g} m/s^2 (a_motor "
            f"{drive.limits.a_motor:.3g}) and a delay of {drive.basin_delay_ms:g} ms (the loop delay "
            f"{drive.limits.loop_delay * 1e3:.3g} ms, at least the preset's {RobustPreset().delay_ms:g}) no "
            "sampled start inside a certifiable level of its basin converged, so no handover gate exists"),
            nums)
    nums["gate_level"] = est.certified
    preset = RobustPreset()
    sig = measurement_sigmas(sensors) if preset.estimator else None
    if sig is None:
        return DesignVerdict(verdict.level, verdict.reason, nums)
    hand = handover_design(est.P, est.level, est.certified, max(est.exit_level, est.level), est.theta_max,
                           sig[0], sig[1], float(config.control_period), spec.physical,
                           preset.residual_theta, preset.residual_x)
    nums.update(gate_enter=hand.c_enter, gate_margin=hand.margin)
    if not hand.clamped:
        return DesignVerdict(verdict.level, verdict.reason, nums)
    why = (f"the state estimate's error bound {hand.margin:.3g} (angle noise {sig[0] * 1e3:.3g} mrad) fills "
           f"the radius {est.level ** 0.5:.3g} of the gate's basin with the drive's limits (motor "
           f"acceleration {a_gate:.3g} m/s^2, delay {drive.basin_delay_ms:g} ms): the "
           "entry is not certified, a catch is left to chance")
    reason = why if verdict.level == "ok" else f"{verdict.reason}; {why}"
    return DesignVerdict("warning", reason, nums)
