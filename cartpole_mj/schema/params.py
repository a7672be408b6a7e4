"""The parameter records and the run rules: every range and cross-field rule, written once.

Thesis symbols (EQUATIONS.md section 2 and Table 4.3 / 6.1):

* ``l`` pendulum length [m], ``g`` gravity [m/s^2], ``r1`` joint viscous friction per unit pendulum
  mass as it enters the SNF (4.2), so that ``theta_ddot`` is damped by ``r1 / l^2``.
* Swing-up gains ``kc, kE, kx, KV, K_Delta, ky`` and target energy ``Ebar*``.

Each field is declared once with its type, range, unit and meaning (:func:`~.core.Num`); the CLI, the
experiment configs, the sweep specs and the plant file all build these records, so they all apply
the same rules. Adding a plant parameter is one line in :class:`PlantParams` (sweeps, experiment
configs and the plant file pick it up from the field list).
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import fields
from typing import Annotated, Any, Literal

from pydantic import Field, Strict, model_validator

from cartpole_mj.schema.core import Num, ParameterError, Range, Size, record, whole_multiple
from cartpole_mj.schema.limits import ACCELERATION_LIMIT, MAX_DURATION, TRACK_HALF_LENGTH, VELOCITY_LIMIT

__all__ = [
    "INNER_LOOPS",
    "MAX_DURATION",
    "MAX_PLANT_DELAY",
    "PLANT_KINDS",
    "RUN_MODES",
    "THESIS_G",
    "THESIS_L",
    "THESIS_R1",
    "VELOCITY_MODES",
    "Count",
    "Finite",
    "Impulse",
    "NonNeg",
    "PIDPBCGains",
    "Physical",
    "PlantParams",
    "Positive",
    "SelectorThresholds",
    "SensorSpec",
    "SwingUpGains",
    "check_run",
    "delay_periods",
    "field_names",
    "field_unit",
]

THESIS_L = 0.484
"""Pendulum length of the thesis rig, Table 4.1 [m]."""
THESIS_G = 9.81
"""Gravitational acceleration, Table 4.1 [m/s^2]."""
THESIS_R1 = 0.0276
"""Joint viscous friction of the thesis rig, Table 4.1 (per unit pendulum mass, see EQUATIONS.md 2)."""

PLANT_KINDS = ("mujoco", "snf")
RUN_MODES = ("full", "swingup", "stabilizer")
VELOCITY_MODES = ("auto", "true", "difference")
MAX_DELAY_MS = 10_000.0
"""Longest actuation delay of a run [ms]."""
MAX_PLANT_DELAY = 1.0
"""Longest actuator / sensor delay inside the MuJoCo model [s] (a ring buffer of delay / timestep)."""
INNER_LOOPS = ("p", "pi")

# the quantities shared by several records: one declaration each
Finite = Num()
NonNeg = Num(Range(0.0))
Positive = Num(Range(0.0, lo_open=True))
Length = Num(Range(1e-2, 1e2), unit="m", doc="pendulum length")
Gravity = Num(Range(0.1, 100.0), unit="m/s^2", doc="gravitational acceleration")
JointFriction = Num(Range(0.0, 10.0), unit="m^2/s",
                    doc="joint viscous friction per unit pendulum mass, SNF (4.2)")
Count = Annotated[int, Strict(), Range(1)]
InnerLoop = Annotated[Literal["p", "pi"], Field(description="inner velocity loop: p or pi",
                                                json_schema_extra={"unit": "p | pi"})]


def field_names(cls: type) -> tuple[str, ...]:
    """The field names of a record, in declaration order."""
    return tuple(f.name for f in fields(cls))


def field_unit(cls: type, name: str) -> tuple[str, str]:
    """``(unit, description)`` of a field (from its :func:`~.core.Num` declaration)."""
    info = cls.__pydantic_fields__[name]  # type: ignore[attr-defined]
    extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
    return str(extra.get("unit", "")), info.description or ""


@record
class Physical:
    """The nominal pendulum the controllers are designed for (the SNF (4.2)).

    Controllers and design code only ever see these three numbers: masses, rail friction and the
    inner loop do not appear in the SNF. The plant may differ from them (model mismatch).
    """

    l: Length = THESIS_L
    g: Gravity = THESIS_G
    r1: JointFriction = THESIS_R1


@record
class PlantParams:
    """Physical parameters of the MuJoCo plant (and the defaults of the rig emulator).

    Attributes
    ----------
    m_c, m_p : cart mass and pendulum (tip) mass [kg]. The thesis gives none; defaults 1.0 / 0.2 kg.
    l, g : pendulum length [m] and gravity [m/s^2] of the *plant*.
    r1 : joint friction per unit pendulum mass; the hinge damping is ``m_p * r1`` [N m s/rad].
    r2 : rail viscous damping [N s/m] (4.1); absent from the SNF.
    kv : velocity-actuator gain [N s/m]; force = kv (v_bar - x_c_dot), clipped to ``force_limit``.
         The cart's effective mass is ``m_c + m_p sin(theta)^2`` (the point-mass pendulum adds none
         when vertical), so the inner loop's time constant lies between ``m_c / kv`` and
         ``(m_c + m_p) / kv`` (quoted as *the* time constant: the slower bound).
    velocity_limit : velocity-command range [m/s] (actuator ctrlrange).
    acceleration_limit : bound on the virtual input ``v`` the loop integrates [m/s^2].
    force_limit : motor force limit [N] (actuator forcerange).
    track_half_length : the slider's joint range is ``[-track_half_length, +track_half_length]`` [m].
    timestep : physics timestep [s].
    rail_friction, hinge_friction : dry (Coulomb) friction of the slider [N] and of the hinge [N m],
        MuJoCo joint ``frictionloss`` (alongside the viscous ``r2`` and ``m_p r1``).
    m_rod : mass of a uniform rod from the pivot to the tip mass [kg] (0: massless rod, today's
        point-mass pendulum). The controllers see the equivalent simple pendulum (:meth:`nominal`).
    inner_loop : ``"p"`` (force = kv (v_bar - x_c_dot), clipped to force_limit) or ``"pi"``
        (force = clip(kv e + ki int e dt, +-force_limit), e = v_bar - x_c_dot, the integral state
        clamped to +-force_limit / ki: anti-windup). See :mod:`cartpole_mj.plant.model`.
    ki : integral gain of the PI loop [N/m] (> 0 with ``"pi"``, 0 with ``"p"``).
    actuation_delay, measurement_delay : MuJoCo actuator / sensor delay [s], whole multiples of the
        timestep (the drive's and the encoder path's latency, inside the plant model).

    The ranges are physically sensible bounds: beyond them MuJoCo or the design numerics break
    down, and a rig command limit of 1e300 would be no limit at all.
    """

    m_c: Num(Range(1e-3, 1e3), unit="kg", doc="cart mass") = 1.0
    m_p: Num(Range(1e-3, 1e3), unit="kg", doc="pendulum (tip) mass") = 0.2
    l: Length = THESIS_L
    g: Gravity = THESIS_G
    r1: JointFriction = THESIS_R1
    r2: Num(Range(0.0, 1e4), unit="N s/m", doc="rail viscous damping (4.1)") = 0.0
    kv: Num(Range(1e-3, 1e7), unit="N s/m", doc="velocity-loop gain") = 325.0
    velocity_limit: Num(Range(1e-3, 20.0), unit="m/s", doc="velocity command range") = VELOCITY_LIMIT
    acceleration_limit: Num(Range(1e-3, 500.0), unit="m/s^2",
                            doc="bound on the virtual input v") = ACCELERATION_LIMIT
    force_limit: Num(Range(1e-3, 1e5), unit="N", doc="motor force limit") = 60.0
    track_half_length: Num(Range(1e-2, 20.0), unit="m",
                           doc="end stops at +-track_half_length") = TRACK_HALF_LENGTH
    timestep: Num(Range(1e-5, 0.05), unit="s", doc="physics timestep") = 0.001
    rail_friction: Num(Range(0.0, 1e4), unit="N",
                       doc="rail dry (Coulomb) friction, slider frictionloss") = 0.0
    hinge_friction: Num(Range(0.0, 100.0), unit="N m",
                        doc="hinge dry (Coulomb) friction, hinge frictionloss") = 0.0
    m_rod: Num(Range(0.0, 1e3), unit="kg", doc="mass of a uniform rod from the pivot to the tip") = 0.0
    inner_loop: InnerLoop = "p"
    ki: Num(Range(0.0, 1e8), unit="N/m", doc="integral gain of the PI velocity loop") = 0.0
    actuation_delay: Num(Range(0.0, MAX_PLANT_DELAY), unit="s",
                         doc="actuator delay (MuJoCo actuator delay)") = 0.0
    measurement_delay: Num(Range(0.0, MAX_PLANT_DELAY), unit="s",
                           doc="measurement delay (MuJoCo sensor delay)") = 0.0

    @model_validator(mode="after")
    def _inner_loop_and_delays(self) -> PlantParams:
        if self.inner_loop == "pi" and not self.ki > 0.0:
            raise ParameterError("ki", f"must be > 0 with inner_loop = \"pi\", got {self.ki!r}")
        if self.inner_loop == "p" and self.ki != 0.0:
            raise ParameterError("ki", f"must be 0 with inner_loop = \"p\" (set inner_loop = \"pi\" for "
                                 f"a PI loop), got {self.ki!r}")
        for name in ("actuation_delay", "measurement_delay"):
            value = getattr(self, name)
            if value and whole_multiple(value, self.timestep) is None:
                raise ParameterError(name, f"{value!r} s is not a whole multiple of the physics timestep "
                                     f"{self.timestep!r} s")
        return self

    @property
    def pendulum_mass(self) -> float:
        """``m_p + m_rod`` [kg]: the whole pendulum."""
        return self.m_p + self.m_rod

    @property
    def pivot_inertia(self) -> float:
        """``I = (m_p + m_rod / 3) l^2`` [kg m^2]: the pendulum's inertia about the hinge."""
        return (self.m_p + self.m_rod / 3.0) * self.l * self.l

    @property
    def com_distance(self) -> float:
        """``h = (m_p + m_rod / 2) l / (m_p + m_rod)`` [m]: pivot to the pendulum's centre of mass."""
        return (self.m_p + self.m_rod / 2.0) * self.l / self.pendulum_mass

    @property
    def equivalent_length(self) -> float:
        """``l_eq = I / (m h)`` [m]: the simple pendulum with the same dynamics (``l`` if m_rod = 0)."""
        if self.m_rod == 0.0:
            return self.l
        return self.pivot_inertia / (self.pendulum_mass * self.com_distance)

    @property
    def inner_loop_time_constant(self) -> float:
        """``(m_c + m_p + m_rod) / kv`` [s]: slowest time constant of the P velocity loop (pendulum
        horizontal)."""
        return (self.m_c + self.m_p + self.m_rod) / self.kv

    @property
    def inner_loop_bandwidth_hz(self) -> float:
        """-3 dB bandwidth of the first-order velocity loop, ``kv / (2 pi (m_c + m_p))`` [Hz]."""
        return 1.0 / (2.0 * math.pi * self.inner_loop_time_constant)

    def nominal(self) -> Physical:
        """The SNF parameters this plant corresponds to.

        The pendulum obeys ``I theta_ddot = m g h sin(theta) - b theta_dot - m h cos(theta) x_c_ddot``
        (``m = m_p + m_rod``, ``b = m_p r1``). Divided by ``I`` it is the SNF (4.2) with
        ``l = l_eq = I / (m h)`` and ``r1 = b l_eq^2 / I`` (the map of the dm_control adapter,
        :mod:`cartpole_mj.envs.suite_design`). With ``m_rod = 0`` these are ``l`` and ``r1`` exactly.
        Dry friction, the inner loop and the delays are not part of the SNF.
        """
        if self.m_rod == 0.0:
            return Physical(l=self.l, g=self.g, r1=self.r1)
        l_eq = self.equivalent_length
        return Physical(l=l_eq, g=self.g, r1=self.m_p * self.r1 * l_eq * l_eq / self.pivot_inertia)


@record
class SwingUpGains:
    """Swing-up gains, Table 4.3 = Table 6.1, and the target energy ``Ebar*`` (4.7)/(6.10).

    ``kx`` is ``k_phi``, ``KV`` is ``K_Omega`` and ``K_Delta`` is ``K_nabla`` of the implicit law (6.15).
    ``d_min`` is the smallest ``|D|`` the law divides by (section 6 of EQUATIONS.md): closer to the
    singularity of (4.11) the denominator is clamped and the event is flagged.
    """

    kc: Num(Range(-1e6, 1e6), Range(1.0, lo_open=True, note=" for a positive-definite Ebar (4.5)")) = 2.0
    kE: Num(Range(-1e6, 1e6), Range(0.0, lo_open=True)) = 1.0
    kx: Num(Range(-1e6, 1e6), Range(0.0, lo_open=True)) = 100.0
    KV: Num(Range(-1e6, 1e6), Range(0.0, lo_open=True)) = 20.0
    K_Delta: Num(Range(-1e6, 1e6), Range(0.0)) = 0.0
    ky: Num(Range(-1e6, 1e6), Range(0.0)) = 4.0
    Ebar_star: Num(Range(-1e6, 1e6), Range(0.0, note=" (the target energy is non-negative, (4.7))"),
                   unit="J/kg", doc="target energy Ebar*") = 1.44
    d_min: Num(Range(-1e6, 1e6), Range(0.0, lo_open=True)) = 0.5


@record
class EnergyPumpingGains:
    """Gains of the saturated energy-pumping swing-up (:mod:`cartpole_mj.controllers.energy_pumping`).

    ``v = sat_a_pump(k_pump (E - E_target) sgn(theta_dot cos theta))``
    ``    - sat_a_cart(kx (x_c - x_c*) + kd x_c_dot)``.
    The pumping bound must exceed the cart-keeping bound, so that far from the target energy the
    energy rate has the sign the pump asks for whatever the cart term does. Defaults: the fastest
    setting of a 72-point grid (a_pump 8-12, a_cart/a_pump 0.6-0.9, kx 12-40, kd 4-8, k_pump 20-40)
    that reaches the handover region from the thesis start on the default MuJoCo plant with the cart
    inside +-0.8 m (docs/notes/fast_swingup.md). ``a_guard > 0`` adds the track guard (the law's module
    docstring): the cart stops at ``|x_c| <= x_guard`` whatever the pump asks.
    """

    a_pump: Num(Range(0.0, 500.0, lo_open=True), unit="m/s^2", doc="bound of the pumping term") = 12.0
    k_pump: Num(Range(0.0, 1e6, lo_open=True), doc="pumping gain [m/s^2 per J/kg]") = 40.0
    a_cart: Num(Range(0.0, 500.0), unit="m/s^2", doc="bound of the cart-keeping term") = 10.8
    kx: Num(Range(0.0, 1e6), unit="1/s^2") = 40.0
    kd: Num(Range(0.0, 1e6), unit="1/s") = 8.0
    E_target: Num(Range(-1.0, 5.0), unit="J/kg", doc="target pendulum energy (0 = homoclinic orbit)") = 0.05
    w_rest: Num(Range(0.0, 10.0), unit="rad/s",
                doc="below this |theta_dot cos theta| near the bottom the pump pushes +a_pump") = 1e-3
    a_guard: Num(Range(0.0, 1000.0), unit="m/s^2",
                 doc="braking bound of the track guard (0: no guard)") = 0.0
    x_guard: Num(Range(0.0, 1e3, lo_open=True), unit="m", doc="|x_c| the track guard stops the cart at") = 0.9
    k_guard: Num(Range(0.0, 1e6, lo_open=True), unit="1/s",
                 doc="slope of the track guard's bound below the braking curve") = 20.0

    @model_validator(mode="after")
    def _dominance(self) -> EnergyPumpingGains:
        if self.a_cart >= self.a_pump:
            raise ParameterError("a_cart", f"must be below a_pump {self.a_pump!r} (the pump must dominate)")
        if self.a_guard > 0.0 and self.k_guard < math.sqrt(self.a_guard / self.x_guard):
            raise ParameterError("k_guard", f"must be >= sqrt(a_guard / x_guard) = "
                                 f"{math.sqrt(self.a_guard / self.x_guard):.6g} (below it the two sides' "
                                 f"bounds of the track guard cross), got {self.k_guard!r}")
        return self


@record
class SelectorThresholds:
    """Selector gates of Section 4.5 / Fig. 4.12 (EQUATIONS.md section 10).

    Enter the stabiliser when ``|theta| <= theta_enter`` (wrapped), ``|theta_dot| <= theta_dot_enter``,
    ``|x_c - x_c*| <= x_enter`` and ``|x_c_dot| <= x_dot_enter``; leave it when ``|theta| >= theta_exit``.
    """

    theta_enter: Num(Range(0.0, lo_open=True), unit="rad") = math.radians(5.0)
    theta_exit: Num(Range(0.0, math.pi, lo_open=True), unit="rad") = math.radians(30.0)
    theta_dot_enter: Num(Range(0.0, lo_open=True), unit="rad/s") = 0.4
    x_enter: Num(Range(0.0, lo_open=True), unit="m") = 0.1
    x_dot_enter: Num(Range(0.0, lo_open=True), unit="m/s") = 0.2

    @model_validator(mode="after")
    def _hysteresis(self) -> SelectorThresholds:
        if self.theta_exit <= self.theta_enter:
            raise ParameterError("theta_exit", f"must exceed theta_enter {self.theta_enter!r} (hysteresis)")
        return self


@record
class PIDPBCGains:
    """PID-PBC gains (4.20), Table 4.4: ``KP, KI, KD, ke, ka, ku``."""

    KP: Finite
    KI: Finite
    KD: Finite
    ke: Finite = 1.0
    ka: Finite = 1.0
    ku: Finite = -2.6356


@record
class SensorSpec:
    """What the sensors do to the state before the controller sees it.

    Attributes
    ----------
    noise_theta : standard deviation of additive Gaussian noise on the angle [rad].
    noise_x : standard deviation of additive Gaussian noise on the cart position [m].
    counts_theta : encoder counts per revolution of the pendulum (0 = no quantisation).
    counts_x : encoder counts per metre of cart travel (0 = no quantisation).
    velocity : ``true`` (exact velocities), ``difference`` (backward difference of the measured
        positions + first-order filter) or ``auto`` (``difference`` as soon as any position is not
        exact, else ``true``).
    velocity_filter_hz : cut-off ``fc`` of the velocity filter [Hz].
    """

    noise_theta: Num(Range(0.0), unit="rad") = 0.0
    noise_x: Num(Range(0.0), unit="m") = 0.0
    counts_theta: Num(Range(0.0), unit="1/rev") = 0.0
    counts_x: Num(Range(0.0), unit="1/m") = 0.0
    velocity: Literal["auto", "true", "difference"] = "auto"
    velocity_filter_hz: Num(Range(0.0, lo_open=True), unit="Hz") = 50.0

    @property
    def positions_exact(self) -> bool:
        """No noise and no quantisation on either position."""
        return not (self.noise_theta or self.noise_x or self.counts_theta or self.counts_x)

    @property
    def differentiates(self) -> bool:
        """Whether velocities are estimated from the measured positions."""
        if self.velocity == "auto":
            return not self.positions_exact
        return self.velocity == "difference"

    @property
    def ideal(self) -> bool:
        """The sensors return the exact state."""
        return self.positions_exact and not self.differentiates

    @property
    def resolution_theta(self) -> float:
        """Angle quantum ``2 pi / counts_theta`` [rad] (0 = exact)."""
        return 2.0 * math.pi / self.counts_theta if self.counts_theta else 0.0

    @property
    def resolution_x(self) -> float:
        """Position quantum ``1 / counts_x`` [m] (0 = exact)."""
        return 1.0 / self.counts_x if self.counts_x else 0.0


@record(error_prefix="impulse_")
class Impulse:
    """Impulsive disturbance: at ``t >= time`` [s] the pendulum rate jumps by ``dtheta_dot`` [rad/s]."""

    time: Num(Range(0.0), unit="s")
    dtheta_dot: Num(unit="rad/s")


def delay_periods(delay_ms: Any, control_period: float) -> int:
    """Control periods in an actuation delay of ``delay_ms`` milliseconds (a whole number of them).

    Errors name ``delay_ms`` and quote the value in ms, as the user gave it.
    """
    if isinstance(delay_ms, bool) or not isinstance(delay_ms, int | float) or not math.isfinite(delay_ms):
        raise ParameterError("delay_ms", f"must be a finite number of ms, got {delay_ms!r}")
    if not 0.0 <= delay_ms <= MAX_DELAY_MS:
        raise ParameterError("delay_ms", f"must be in [0, {MAX_DELAY_MS:g}] ms, got {delay_ms:g} ms")
    n = whole_multiple(delay_ms * 1e-3, control_period)
    if n is None:
        raise ParameterError("delay_ms", f"{delay_ms:g} ms is not a whole multiple of the control "
                             f"period {control_period * 1e3:g} ms")
    return n


# --- RunConfig ------------------------------------------------------------------------------------

@record
class _RunRules:
    """The rules of :class:`cartpole_mj.compose.simulate.RunConfig` (built by :func:`check_run`)."""

    plant: Literal["mujoco", "snf"]
    mode: Literal["full", "swingup", "stabilizer"]
    scheme: str
    stabilizer: str | None
    duration: Num(Range(0.0, MAX_DURATION, lo_open=True), unit="s")
    control_period: Num(Range(1e-5, 0.1), unit="s")
    theta0: Num(Range(-100.0, 100.0, lo_open=True, hi_open=True), unit="rad")
    x_c0: Finite
    theta_dot0: Num(Range(-100.0, 100.0, lo_open=True, hi_open=True), unit="rad/s")
    x_c_dot0: Finite
    Q: Annotated[tuple[NonNeg, ...], Strict(False), Size(4)]
    R: Num(Range(1e-6, 1e6))
    timestep: float
    track_half_length: float
    velocity_limit: float
    x_ref_max: float

    @model_validator(mode="after")
    def _cross(self) -> _RunRules:
        if self.duration < self.control_period * (1.0 - 1e-9):
            raise ParameterError("duration", f"must be at least one control period "
                                 f"({self.control_period:g} s), got {self.duration!r}")
        if self.plant == "mujoco" and whole_multiple(self.control_period, self.timestep) is None:
            raise ParameterError("control_period", f"{self.control_period!r} s is not a whole multiple of "
                                 f"the physics timestep {self.timestep!r} s")
        if not abs(self.x_c0) < self.track_half_length:
            raise ParameterError("x_c0", f"must be inside the track (|x_c| < track_half_length = "
                                 f"{self.track_half_length:g} m), got {self.x_c0!r}")
        if not abs(self.x_c_dot0) < self.velocity_limit:
            raise ParameterError("x_c_dot0", f"must be within the velocity limit (|x_c_dot| < "
                                 f"velocity_limit = {self.velocity_limit:g} m/s), got {self.x_c_dot0!r}")
        if not self.x_ref_max < self.track_half_length:
            raise ParameterError("x_ref", "the reference must stay strictly inside the track "
                                 f"(|x_c*| < {self.track_half_length:g} m)")
        return self


def check_run(config: Any, schemes: Collection[str], stabilizers: Collection[str], schedule_type: type
              ) -> tuple[tuple[float, float, float, float], tuple[float, ...]]:
    """Validate a :class:`~cartpole_mj.compose.simulate.RunConfig`; returns its ``x0`` and ``Q`` as float
    tuples.

    ``schemes`` / ``stabilizers`` are the names the caller's registry knows and ``schedule_type`` the
    reference schedule's class (the schema sits below the core records and the registry and imports
    neither). Field names in errors are the RunConfig's (``duration``,
    ``x_ref``...) and ``theta0 / x_c0 / theta_dot0 / x_c_dot0`` for the entries of ``x0``.
    """
    for name, cls, optional in (("plant_params", PlantParams, False), ("nominal", Physical, True),
                                ("swingup", SwingUpGains, False), ("selector", SelectorThresholds, False),
                                ("x_ref", schedule_type, False)):
        value = getattr(config, name)
        if not (isinstance(value, cls) or (optional and value is None)):
            hint = (" (parse 'T:X,...' with cartpole_mj.core.reference.parse_schedule)"
                    if name == "x_ref" else "")
            kind = getattr(cls, "__name__", cls)
            raise ParameterError(name, f"must be a {kind}{' or None' if optional else ''}, got "
                                 f"{type(value).__name__} {value!r}{hint}")
    for name in ("x0", "Q"):
        value = getattr(config, name)
        if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
            raise ParameterError(name, f"must be a sequence of 4 numbers, got {type(value).__name__} "
                                 f"{value!r}")
    if not isinstance(config.scheme, str) or config.scheme not in schemes:
        raise ParameterError("scheme", f"unknown scheme {config.scheme!r}; choose from "
                             f"{', '.join(schemes)}")
    if config.stabilizer is not None and (not isinstance(config.stabilizer, str)
                                          or config.stabilizer not in stabilizers):
        raise ParameterError("stabilizer", f"unknown stabilizer {config.stabilizer!r}; choose from "
                             f"{', '.join(stabilizers)}")
    x0 = tuple(config.x0)
    if len(x0) != 4:
        raise ParameterError("x0", f"must be 4 numbers (theta, x_c, theta_dot, x_c_dot), got {x0!r}")
    p = config.plant_params
    rules = _RunRules(plant=config.plant, mode=config.mode, scheme=config.scheme,
                      stabilizer=config.stabilizer, duration=config.duration,
                      control_period=config.control_period, theta0=x0[0], x_c0=x0[1], theta_dot0=x0[2],
                      x_c_dot0=x0[3], Q=tuple(config.Q), R=config.R, timestep=p.timestep,
                      track_half_length=p.track_half_length, velocity_limit=p.velocity_limit,
                      x_ref_max=float(config.x_ref.max_abs()))
    return (rules.theta0, rules.x_c0, rules.theta_dot0, rules.x_c_dot0), rules.Q
