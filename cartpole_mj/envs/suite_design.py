"""Gains, Ebar* and selector gates of the thesis schemes for dm_control's cart-pole.

Everything here is the project's own design machinery applied to the suite pendulum; nothing is
tuned on the suite environment itself:

1. **Nominal pendulum.** :meth:`SuitePendulum.physical` gives the SNF (4.2) of the suite pole:
   ``l = l_eq = I_p / (m_p l_com)``, ``r1 = d l_eq^2 / I_p``.
2. **Command limits.** The motor gives ``|F| <= gear * ctrl_max``. :func:`acceleration_budget` is the
   largest cart acceleration the feedback-linearising force can deliver at *every* angle while the
   pole moves at up to the homoclinic-orbit speed ``theta_dot^2 = 2 (g / l_eq)(1 - cos theta)``
   (4.6): that is the scheme's ``CommandLimits.acceleration``, so saturation of the motor is rare.
3. **Stabiliser.** LQR (4.34)-(4.39) on ``(A, B)`` of the nominal pendulum with the thesis weights
   ``Q = diag(1, 60, 1, 12)``, ``R = 1``, and PID-PBC / IDA-PBC by gain matching ``K_LIN = -K_LQR``
   (:func:`cartpole_mj.compose.registry.make_stabilizer`).
4. **Selector: gates from the basin estimate.** The handover goes through the
   :class:`~cartpole_mj.blocks.selector.BasinSelector` for every swing-up law, with the levels of the
   robust preset's basin estimate of the stabiliser (:func:`cartpole_mj.compose.robust.preset_basin`) on the
   SNF of the suite pole (``l_eq``, ``r1``) with the suite's limits (:meth:`SuiteDesign.selector_for`).
   Nothing is scaled by hand (the earlier search of a ``gate_scale`` of the thesis gates, which ended
   at 4.73x, is gone); :attr:`SuiteDesign.thresholds` keeps the thesis gates for reference only.
5. **Swing-up gains and Ebar* of the thesis law.** A seeded random search, refined by a (1+1) evolution
   strategy, over ``(kc, kE, KV margin, kx, ky, Ebar*)`` (:data:`SEARCH_SPACE`;
   ``K_Delta = 0`` as in Table 4.3; :data:`WIDE_SEARCH_SPACE` also searches ``K_Delta``) on the
   project's SNF plant (:class:`~cartpole_mj.plant.snf.SNFPlant`, the
   model the laws are derived on) with the acceleration budget above. ``KV`` is not searched: it is
   set from the exact lower bound of the denominator ``D`` (:func:`swingup_d_lower_bound`, (4.11))
   plus the searched margin, so every candidate passes :func:`check_swingup`. Each candidate is
   scored by the suite's smooth reward (:mod:`cartpole_mj.plant.suite_reward`) along SNF runs from
   initial states drawn like the suite's swing-up task but with a *design* seed (never the scoring
   seeds), with the force the partial feedback linearisation would apply
   (:meth:`SuitePendulum.pfl_force`), handing over through the basin selector of item 4.
   Candidates whose cart leaves ``rail - cart_clearance`` score 0.
6. **Other swing-up laws** (``--swingup NAME``) are built by their registered factory
   (:func:`cartpole_mj.compose.registry.make_swingup_law`) from the suite's nominal pendulum, limits and
   rail (:meth:`SuiteDesign.context`); e.g. energy pumping designs its gains from those
   (:func:`cartpole_mj.design.energy_pumping.energy_pumping_gains`). No search, no suite tuning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.scheme import ControlScheme, coordinate_map_for
from cartpole_mj.blocks.selector import BasinSelector
from cartpole_mj.compose import laws  # noqa: F401 - registers the laws that need composition (optimal)
from cartpole_mj.compose.registry import (
    DEFAULT_STABILIZER,
    DEFAULT_SWINGUP_LAW,
    SWINGUP_LAW_SUITE_ACCELERATION,
    DesignSpec,
    SwingUpContext,
    make_stabilizer,
    make_swingup,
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
from cartpole_mj.core.reference import Schedule
from cartpole_mj.design.swingup import check_swingup, swingup_d_lower_bound
from cartpole_mj.plant.snf import SNFPlant, snf_rhs
from cartpole_mj.plant.suite_plant import SuitePendulum
from cartpole_mj.plant.suite_reward import smooth_reward
from cartpole_mj.simulation.loop import run_loop

__all__ = [
    "SEARCH_SPACE",
    "WIDE_SEARCH_SPACE",
    "SuiteDesign",
    "acceleration_budget",
    "design_for_suite",
    "hanging_growth_rate",
    "snf_suite_return",
    "suite_initial_states",
]

SEARCH_SPACE: dict[str, tuple[float, float, str]] = {
    "kc": (1.05, 5.0, "log"),
    "kE": (0.1, 30.0, "log"),
    "KV_margin": (0.3, 30.0, "log"),
    "kx": (0.3, 300.0, "log"),
    "ky": (0.1, 30.0, "log"),
    "Ebar_star": (0.0, 1.0, "lin"),
}
"""Ranges of the swing-up search: ``(low, high, log|lin)`` per design variable."""

WIDE_SEARCH_SPACE: dict[str, tuple[float, float, str]] = {
    "kc": (1.01, 20.0, "log"),
    "kE": (0.01, 100.0, "log"),
    "KV_margin": (0.05, 100.0, "log"),
    "kx": (0.01, 1000.0, "log"),
    "ky": (0.01, 100.0, "log"),
    "Ebar_star": (0.0, 5.0, "lin"),
    "K_Delta": (0.0, 30.0, "lin"),
}
"""A wider space (with ``K_Delta``) for the study of the swing-up's best achievable return."""


@dataclass(frozen=True)
class SuiteDesign:
    """Everything a thesis scheme needs to run on the suite cart-pole.

    Attributes
    ----------
    pendulum : SuitePendulum
        Constants of the suite model.
    spec : DesignSpec
        Nominal pendulum ``(l_eq, g, r1)`` and LQR weights of the stabiliser.
    swingup : SwingUpGains
        Swing-up gains and ``Ebar*`` (passes (4.11) by construction).
    thresholds : SelectorThresholds
        The thesis gates (reference only: every scheme on the suite hands over through the basin
        selector, :meth:`selector_for`).
    limits : CommandLimits
        Acceleration budget and velocity limit of the integrator.
    design_return : float
        Mean suite return of the chosen gains on the SNF design runs (not a suite measurement).
    candidates : int
        Number of candidates the search evaluated.
    """

    pendulum: SuitePendulum
    spec: DesignSpec
    swingup: SwingUpGains
    thresholds: SelectorThresholds
    limits: CommandLimits
    design_return: float = math.nan
    candidates: int = 0
    _stabilizers: tuple[str, ...] = ()
    """Stabilisers whose basin selector :meth:`as_dict` reports (those the command runs)."""

    def selector_for(self, stabilizer: str, limits: CommandLimits | None = None) -> BasinSelector:
        """The basin selector of ``stabilizer`` on the suite pole (levels of the preset's estimate for
        ``limits``, default the acceleration budget)."""
        from cartpole_mj.compose.robust import basin_selector_for

        return basin_selector_for(stabilizer, self.spec, limits or self.limits)

    def plant(self) -> PlantParams:
        """The nominal project plant of the suite pole a law's design may use (limits, rail)."""
        return nominal_design_plant(self.spec.physical, self.limits.velocity, self.limits.acceleration,
                                    self.pendulum.rail)

    def limits_for(self, swingup_law: str) -> CommandLimits:
        """The loop's limits for ``swingup_law``: the acceleration budget, unless the law's suite design
        assumes another bound on ``v`` (:data:`cartpole_mj.compose.registry.SWINGUP_LAW_SUITE_ACCELERATION`: a
        plan on the suite's model whose binding limit is the motor's force range)."""
        a = SWINGUP_LAW_SUITE_ACCELERATION.get(swingup_law)
        return self.limits if a is None else CommandLimits(self.limits.velocity, a)

    def context(self, scheme: str = "explicit", x0: ExplicitState | None = None,
                swingup_law: str = DEFAULT_SWINGUP_LAW, task: str = "swingup") -> SwingUpContext:
        """The :class:`~cartpole_mj.compose.registry.SwingUpContext` of ``swingup_law`` on the suite
        (``task``)."""
        return SwingUpContext(scheme, self.swingup, self.spec, self.limits_for(swingup_law),
                              self.pendulum.timestep, x0, self.plant(), task)

    def scheme(self, swingup_law: str = "thesis", scheme: str = "explicit", stabilizer: str | None = None,
               robust: bool = False, x0: ExplicitState | None = None, task: str = "swingup") -> ControlScheme:
        """The scheme on the suite: ``swingup_law`` + stabiliser + the basin selector (every law).

        ``thesis`` uses the searched gains (with ``robust``: the robust preset's adaptive wrapper);
        the stabiliser defaults to the scheme's thesis one for ``thesis`` and to LQR (the preset's)
        for the other laws.
        """
        from cartpole_mj.compose.robust import build_swingup_scheme

        return build_swingup_scheme(swingup_law, scheme, stabilizer, self.swingup, self.thresholds,
                                    self.spec, self.pendulum.timestep, self.limits_for(swingup_law), "full",
                                    robust, x0, self.plant(), basin_handover=True, suite_task=task)

    def as_dict(self) -> dict:
        """JSON-friendly summary (gains, gates, limits, nominal pendulum)."""
        sw = self.swingup
        th = self.thresholds
        ph = self.spec.physical
        return {
            "nominal": {"l_eq": ph.l, "g": ph.g, "r1": ph.r1},
            "limits": {"acceleration": self.limits.acceleration, "velocity": self.limits.velocity},
            "swingup": {"kc": sw.kc, "kE": sw.kE, "kx": sw.kx, "KV": sw.KV, "K_Delta": sw.K_Delta,
                        "ky": sw.ky, "Ebar_star": sw.Ebar_star, "d_min": sw.d_min},
            "selector": {"theta_enter_deg": math.degrees(th.theta_enter),
                         "theta_exit_deg": math.degrees(th.theta_exit),
                         "theta_dot_enter": th.theta_dot_enter, "x_enter": th.x_enter,
                         "x_dot_enter": th.x_dot_enter},
            "basin_selector": {
                name: {"c_enter": sel.c_enter, "c_exit": sel.c_exit,
                       "theta_exit_deg": math.degrees(sel.theta_exit),
                       "theta_max_deg": math.degrees(sel.theta_max)}
                for name, sel in ((n, self.selector_for(n)) for n in self._stabilizers)},
            "Q": list(self.spec.Q), "R": self.spec.R,
            "design_return_snf": self.design_return, "candidates": self.candidates,
            "hanging_growth_rate": hanging_growth_rate(sw, ph),
        }


def acceleration_budget(pendulum: SuitePendulum, samples: int = 721) -> float:
    """Largest ``a`` with ``|pfl_force(theta, theta_dot, 0, +-a)| <= force_limit`` on the orbit (4.6).

    The feedback-linearising force is affine in ``a``: ``F = m_eff(theta) a + f0(theta, theta_dot)``;
    the budget is ``min over theta, sign of (F_max - |f0|) / m_eff`` with ``theta_dot`` at its
    homoclinic value, the fastest the swing-up ever moves the pole.
    """
    th = np.linspace(-math.pi, math.pi, samples)
    w = np.sqrt(np.maximum(0.0, 2.0 * (pendulum.g / pendulum.l_eq) * (1.0 - np.cos(th))))
    f0 = np.abs(pendulum.pfl_force(th, w, 0.0, 0.0))
    m_eff = pendulum.pfl_force(th, w, 0.0, 1.0) - pendulum.pfl_force(th, w, 0.0, 0.0)
    budget = float(np.min((pendulum.force_limit - f0) / m_eff))
    if not budget > 0.0:
        raise ParameterError("force_limit", f"the motor cannot hold the pole on its orbit ({budget:.3g})")
    return budget


def suite_initial_states(task: str, n: int, seed: int) -> list[ExplicitState]:
    """Initial states drawn like the suite's ``Balance.initialize_episode`` (its distribution)."""
    rs = np.random.RandomState(seed)
    out = []
    for _ in range(n):
        if task == "swingup":
            x, th = 0.01 * rs.randn(), math.pi + 0.01 * rs.randn()
        elif task == "balance":
            x, th = rs.uniform(-0.1, 0.1), rs.uniform(-0.034, 0.034)
        else:
            raise ParameterError("task", f"must be swingup or balance, got {task!r}")
        xd, thd = 0.01 * rs.randn(2)
        out.append(ExplicitState(float(th), float(x), float(thd), float(xd)))
    return out


def snf_suite_return(pendulum: SuitePendulum, spec: DesignSpec, gains: SwingUpGains,
                     selector: BasinSelector, limits: CommandLimits, x0: ExplicitState,
                     scheme: str = "explicit", stabilizer: str | None = None, time_limit: float = 10.0,
                     cart_clearance: float = 0.2) -> float:
    """Suite smooth return of one scheme run on the nominal SNF plant (the design's objective).

    The thesis law with ``gains`` hands over through ``selector`` (the design's basin selector of
    the stabiliser, :meth:`SuiteDesign.selector_for`). Reward of step ``k`` is taken at the state
    after the step with the action the feedback linearisation would apply during it, as the suite
    does; 0 if the cart passes ``rail - cart_clearance``.
    """
    ts = pendulum.timestep
    plant = SNFPlant(spec.physical, ts, 4, limits)
    stab = stabilizer or DEFAULT_STABILIZER[scheme]
    sch = ControlScheme(make_swingup(scheme, gains, spec), make_stabilizer(stab, spec), selector, ts, limits,
                        spec.physical.l, "full")
    c = run_loop(plant, sch, x0, time_limit, Schedule()).columns()
    if not np.all(np.isfinite(c["x_c"])) or np.max(np.abs(c["x_c"])) > pendulum.rail - cart_clearance:
        return 0.0
    force = pendulum.pfl_force(c["theta"][:-1], c["theta_dot"][:-1], c["x_c_dot"][:-1], c["v"][:-1])
    u = np.clip(force / pendulum.gear, -pendulum.ctrl_max, pendulum.ctrl_max)
    return float(np.sum(smooth_reward(c["theta"][1:], c["x_c"][1:], c["theta_dot"][1:], u)))


def hanging_growth_rate(gains: SwingUpGains, physical: Physical, scheme: str = "explicit") -> float:
    """Largest real part of the eigenvalues of the swing-up closed loop linearised at the hanging rest.

    The SNF (4.2) under the swing-up law of ``scheme``, Jacobian by central differences at
    ``(pi, 0, 0, 0)``. Near the bottom the law is linear in the state, so a deviation ``delta0`` grows
    like ``exp(sigma t)``: leaving the bottom takes about ``ln(0.5 / delta0) / sigma`` seconds.
    """
    spec = DesignSpec(physical)
    law = make_swingup(scheme, gains, spec)
    cmap = coordinate_map_for(law, physical.l)

    def rhs(z: np.ndarray) -> np.ndarray:
        x = ExplicitState(*(float(c) for c in z))
        v, _ = law(x if cmap is None else cmap(x), 0.0)
        return np.array(snf_rhs(x, v, physical))

    z0 = np.array([math.pi, 0.0, 0.0, 0.0])
    h = 1e-6
    jac = np.column_stack([(rhs(z0 + h * e) - rhs(z0 - h * e)) / (2.0 * h) for e in np.eye(4)])
    return float(np.max(np.linalg.eigvals(jac).real))


def _decode(u: np.ndarray, space: dict[str, tuple[float, float, str]]) -> dict[str, float]:
    """Map a point of the unit cube onto the search space."""
    out = {}
    for ui, (name, (lo, hi, kind)) in zip(u, space.items(), strict=True):
        out[name] = (float(math.exp(math.log(lo) + ui * (math.log(hi) - math.log(lo)))) if kind == "log"
                     else float(lo + ui * (hi - lo)))
    return out


def _candidate(z: dict[str, float], physical: Physical) -> SwingUpGains:
    probe = SwingUpGains(kc=z["kc"], kE=z["kE"], KV=1.0, Ebar_star=z["Ebar_star"])
    kv = 1.0 - swingup_d_lower_bound(probe, physical) + z["KV_margin"]
    gains = SwingUpGains(kc=z["kc"], kE=z["kE"], kx=z["kx"], KV=kv, K_Delta=z.get("K_Delta", 0.0), ky=z["ky"],
                         Ebar_star=z["Ebar_star"], d_min=min(0.5, 0.5 * z["KV_margin"]))
    check_swingup(gains, physical)
    return gains


def design_for_suite(pendulum: SuitePendulum, candidates: int = 120, refine: int = 120,
                     design_seed: int = 20261214,
                     design_episodes: int = 3, Q: tuple[float, float, float, float] = (1.0, 60.0, 1.0, 12.0),
                     R: float = 1.0, scheme: str = "explicit", stabilizer: str | None = None,
                     velocity_limit: float | None = None, acceleration_limit: float | None = None,
                     search_space: dict[str, tuple[float, float, str]] | None = None,
                     stabilizers: tuple[str, ...] = ()) -> SuiteDesign:
    """Design the scheme for the suite pendulum (module docstring). Deterministic for a given seed.

    Parameters
    ----------
    pendulum : SuitePendulum
        From :func:`~cartpole_mj.plant.suite_plant.suite_pendulum`.
    candidates : int
        Swing-up candidates of the random search (0: the thesis Table 4.3 gains with ``Ebar* = 0``
        and the thesis gates, no search).
    refine : int
        Steps of the (1+1) evolution strategy that refines the best random candidate.
    design_seed : int
        Seed of the search and of the design initial states.
    design_episodes : int
        SNF runs per candidate.
    Q, R : LQR weights of the stabiliser (thesis (4.37) by default).
    scheme, stabilizer : which scheme the search scores (the swing-up law is shared by name).
    velocity_limit : float, optional
        Integrator velocity limit [m/s]; default ``sqrt(a_max * rail)``, the speed a constant
        acceleration reaches over the rail's half-length.
    acceleration_limit : float, optional
        Override of the acceleration budget ``a_max`` [m/s^2] (a study of what the laws would do
        with more force; on the suite the motor then saturates).
    search_space : dict, optional
        Ranges of the design variables (default :data:`SEARCH_SPACE`; see :data:`WIDE_SEARCH_SPACE`).
    stabilizers : tuple of str
        Stabilisers whose basin selector the summary (:meth:`SuiteDesign.as_dict`) reports.
    """
    if candidates < 0 or refine < 0 or design_episodes < 1:
        raise ParameterError("candidates", "candidates and refine must be >= 0, design_episodes >= 1")
    physical = pendulum.physical()
    spec = DesignSpec(physical, Q, R)
    a_max = acceleration_budget(pendulum) if acceleration_limit is None else float(acceleration_limit)
    if not (math.isfinite(a_max) and a_max > 0.0):
        raise ParameterError("acceleration_limit", f"must be a finite number > 0, got {a_max!r}")
    vmax = velocity_limit if velocity_limit is not None else math.sqrt(a_max * pendulum.rail)
    limits = CommandLimits(velocity=vmax, acceleration=a_max)
    stabs = tuple(stabilizers)
    if candidates == 0:
        gains = SwingUpGains(Ebar_star=0.0)
        check_swingup(gains, physical)
        return SuiteDesign(pendulum, spec, gains, SelectorThresholds(), limits, candidates=0,
                           _stabilizers=stabs)
    rng = np.random.default_rng(design_seed)
    x0s = suite_initial_states("swingup", design_episodes, design_seed)
    from cartpole_mj.compose.robust import basin_selector_for

    selector = basin_selector_for(stabilizer or DEFAULT_STABILIZER[scheme], spec, limits)

    def score(u: np.ndarray) -> tuple[float, SwingUpGains]:
        gains = _candidate(_decode(u, space), physical)
        value = float(np.mean([snf_suite_return(pendulum, spec, gains, selector, limits, x0,
                                                scheme, stabilizer) for x0 in x0s]))
        return value, gains

    space = SEARCH_SPACE if search_space is None else search_space
    dim = len(space)
    best_u = rng.uniform(size=dim)
    best = score(best_u)
    for _ in range(candidates - 1):
        u = rng.uniform(size=dim)
        trial = score(u)
        if trial[0] > best[0]:
            best_u, best = u, trial
    # (1+1) evolution strategy around the best sample, step adapted by the 1/5 success rule
    sigma = 0.1
    for _ in range(refine):
        u = np.clip(best_u + sigma * rng.standard_normal(dim), 0.0, 1.0)
        trial = score(u)
        if trial[0] > best[0]:
            best_u, best = u, trial
            sigma = min(0.3, sigma * 1.5)
        else:
            sigma = max(0.01, sigma * 0.9)
    return SuiteDesign(pendulum, spec, best[1], SelectorThresholds(), limits, design_return=best[0],
                       candidates=candidates + refine, _stabilizers=stabs)
