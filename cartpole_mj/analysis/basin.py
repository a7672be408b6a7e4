"""Region of attraction of a stabiliser, estimated from seeded simulations (issue 10).

The estimate is a sublevel set of a Lyapunov-type function that a selector can test in
microseconds. Two functions are offered:

``quadratic`` (default, every stabiliser)
    ``V(x) = e^T P e`` with ``e = (wrap(theta), x_c - x_c*, theta_dot, x_c_dot)`` and ``P`` the
    Riccati solution of the LQR design (4.34)-(4.37). All three stabilisers share this
    linearisation (the PID-PBC and IDA-PBC gains are matched to ``K_LQR``, (4.39) / Algorithm 6.1),
    so ``V`` is a local Lyapunov function of each closed loop on the SNF.
``storage``
    ``V(x) = Hd(x) - Hd(x*)``: the law's own closed-loop energy (section 7 / (6.19)). Its Md is
    positive definite only inside the 29.34-deg sign change of ``K(theta)`` / ``b^T Md b``, so a level
    of ``Hd`` is only meaningful together with the angle bound below.

Procedure (:func:`estimate_basin`):

1. Draw ``n`` seeded samples ``e`` in the full 4-D error space: uniformly distributed directions on
   the ellipsoid ``e^T P e = 1`` scaled to a level ``c`` drawn uniformly in ``[0, c_max]``, and a
   reference ``x_c*`` uniform in ``[-ref_range, ref_range]`` (the state is ``x = x* + e``).
2. Run the stabiliser alone (mode ``stabilizer``) from each sample on the chosen plant: the nominal
   SNF (vectorised here, RK4 as :class:`~cartpole_mj.plant.snf.SNFPlant`, optional actuation delay)
   or a MuJoCo plant (the batch engine, :func:`cartpole_mj.compose.simulate.simulate_batch`, through a
   runner the composition layer passes in: :func:`cartpole_mj.compose.basin.mujoco_runner`).
3. A sample *converges* if at the end ``|theta| < 2 deg``, ``|x_c - x_c*| < 0.05 m``,
   ``|theta_dot| < 0.1 rad/s`` (the run metrics' verdict plus a rate bound), and if along the way
   ``|theta|`` stayed below ``theta_max`` (where the selector lets go, see :func:`singular_angle`)
   and the cart stayed on the track.
4. The selector never enters beyond ``|theta| = theta_max``, so only samples inside that angle are
   candidates. ``level`` is the smallest ``V`` of a failing candidate (every candidate below it
   converged), or the largest sampled ``V`` when none failed; ``certified = margin * level``; the
   certified set is ``{V <= certified, |theta| < theta_max}``. ``exit_level`` is the largest
   ``e^T P e`` that the runs started inside the certified set reach on their way in.

Nothing here is hand-typed: ``P`` comes from the LQR design, ``theta_max`` from the gains.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.core._math import wrap_angle
from cartpole_mj.core.coords import ExplicitState, to_implicit
from cartpole_mj.core.params import ParameterError, Physical, PlantParams

__all__ = [
    "BASIN_PLANTS",
    "LYAPUNOV_KINDS",
    "BasinEstimate",
    "SampleRunner",
    "estimate_basin",
    "lyapunov_values",
    "quadratic_form",
    "run_samples",
    "singular_angle",
    "theta_max_for",
]

BASIN_PLANTS = ("snf", "mujoco")
LYAPUNOV_KINDS = ("quadratic", "storage")
CONVERGED_THETA = math.radians(2.0)
CONVERGED_X = 0.05
CONVERGED_THETA_DOT = 0.1
SINGULAR_FRACTION = 0.9
"""``theta_max`` of a PBC law is this fraction of its singular angle (a 10 % margin)."""
C_MAX_FACTOR = 4.0
"""Default ``c_max`` is this multiple of the level whose ellipsoid touches ``|theta| = theta_max``."""
MAX_EXPANSIONS = 2
EXPANSION = 4.0
"""With the default ``c_max``, a draw in which no candidate fails is repeated with ``c_max`` four
times larger (new samples), at most twice."""
SNF_SUBSTEPS = 2
"""RK4 steps per control period of the vectorised SNF runs (the reference plant uses 4; at
``Ts = 1 ms`` the difference in the states is far below the convergence tolerances)."""
LQR_THETA_MAX = math.pi / 2.0
"""LQR has no singularity; its ``theta_max`` is the horizontal (beyond it ``V`` means nothing)."""


def singular_angle(law: Any) -> float | None:
    """Angle ``|theta|`` at which the law's denominator changes sign, or None (LQR).

    PID-PBC: ``K(theta) = ke + ka KD + ku KD cos^2(theta) = 0`` (4.20).
    IDA-PBC: ``b^T Md b = a1 x_p^2 + Dx y_p^2 = 0``, i.e. ``tan^2(theta) = -Dx / a1`` (6.21).
    """
    gains = getattr(law, "gains", None)
    if gains is None:
        return None
    if hasattr(gains, "ku"):
        k0 = gains.ke + gains.ka * gains.KD
        c2 = -k0 / (gains.ku * gains.KD) if gains.ku * gains.KD != 0 else -1.0
        return math.acos(math.sqrt(c2)) if 0.0 <= c2 <= 1.0 else None
    if hasattr(gains, "Dx"):
        t2 = -gains.Dx / gains.a1 if gains.a1 != 0 else -1.0
        return math.atan(math.sqrt(t2)) if t2 >= 0.0 else None
    return None


def theta_max_for(law: Any) -> float:
    """Largest ``|theta|`` at which the stabiliser may be held (a margin below its singularity)."""
    ang = singular_angle(law)
    return LQR_THETA_MAX if ang is None else SINGULAR_FRACTION * ang


def quadratic_form(P: Any, e: tuple[Any, Any, Any, Any]) -> Any:
    """``e^T P e`` for a 4x4 ``P`` (nested sequence) and ``e`` of floats or arrays."""
    total = 0.0 * e[0]
    for i in range(4):
        row = P[i]
        acc = row[i] * e[i]
        for j in range(i + 1, 4):
            acc = acc + 2.0 * row[j] * e[j]
        total = total + acc * e[i]
    return total


def lyapunov_values(kind: str, P: Any, law: Any, x: ExplicitState, x_c_ref: Any, l: float) -> Any:
    """``V(x)`` of ``kind`` (module docstring) for floats or arrays."""
    if kind == "quadratic":
        return quadratic_form(P, (wrap_angle(x[0]), x[1] - x_c_ref, x[2], x[3]))
    if kind == "storage":
        implicit = getattr(law, "coordinates", "explicit") == "implicit"

        def hd(s: ExplicitState) -> Any:
            return law.storage(to_implicit(s, l) if implicit else s, x_c_ref)

        zero = 0.0 * np.asarray(x[0]) if not isinstance(x[0], float) else 0.0
        eq = ExplicitState(zero, x_c_ref + zero, zero, zero)
        return hd(x) - hd(eq)
    raise ParameterError("lyapunov", f"must be one of {', '.join(LYAPUNOV_KINDS)}, got {kind!r}")


@dataclass(frozen=True)
class BasinEstimate:
    """Result of :func:`estimate_basin` (see module docstring)."""

    stabilizer: str
    lyapunov: str
    plant: str
    P: tuple[tuple[float, ...], ...]
    level: float
    """Largest sampled level below which every sample converged."""
    sample_bound: bool
    """No candidate failed: ``level`` is the largest sampled candidate level, a lower bound of the
    true one (raise ``c_max`` to find the edge)."""
    certified: float
    """``margin * level``: the level a selector may enter at."""
    margin: float
    theta_max: float
    exit_level: float
    """Largest ``e^T P e`` that the converging runs started inside ``certified`` reach on the way."""
    c_max: float
    n_samples: int
    n_converged: int
    seed: int
    duration: float
    delay_ms: float
    plant_params: dict[str, float] | None
    samples: dict[str, list[float]] = field(repr=False, default_factory=dict)
    """Per sample: ``theta, x_c, theta_dot, x_c_dot, x_c_ref, V, converged`` (the empirical map)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BasinEstimate:
        """Inverse of :meth:`to_dict` (``P`` back to a tuple of tuples)."""
        d = dict(d)
        d["P"] = tuple(tuple(float(c) for c in row) for row in d["P"])
        return cls(**d)

    def summary(self) -> dict[str, Any]:
        """The estimate without the per-sample map."""
        out = self.to_dict()
        out.pop("samples")
        return out


def _draw(P: np.ndarray, n: int, c_max: float, ref_range: float, rng: np.random.Generator
          ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` error vectors (rows) with ``e^T P e`` uniform in ``[0, c_max]`` and the references."""
    L = np.linalg.cholesky(P)  # P = L L^T, e = L^-T z gives e^T P e = |z|^2
    z = rng.standard_normal((n, 4))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    levels = rng.uniform(0.0, c_max, n)
    z *= np.sqrt(levels)[:, None]
    e = np.linalg.solve(L.T, z.T).T
    ref = rng.uniform(-ref_range, ref_range, n) if ref_range > 0 else np.zeros(n)
    return e, ref


def motor_limited_snf(physical: Physical, control_period: float, substeps: int, limits: CommandLimits,
                      batch_size: int, a_motor: float, tau: float) -> Any:
    """The nominal SNF whose cart follows the velocity command through a saturated first-order loop.

    The plant's P velocity loop pushes with ``F = kv (v_bar - x_c_dot)``, at most ``F_max``: the cart
    accelerates at ``(v_bar - x_c_dot) / tau`` (``tau = m / kv``), at most ``a_motor`` ((L1) of
    :mod:`cartpole_mj.design.limits`). Over one period of a held ``v_bar`` the unsaturated loop
    closes the fraction ``1 - exp(-Ts / tau)`` of the velocity error, so the cart input of (4.2) is
    the constant ``clip((v_bar - x_c_dot)(1 - exp(-Ts/tau)) / Ts, +-a_motor)`` (exact for the
    unsaturated loop at any ``tau``, stable for ``tau`` below the period; ``tau = 0``: the cart reaches
    ``v_bar`` within the period if the motor can). The command ``v`` reaches the cart only through
    ``v_bar``, as on the real plant; the integrator still saturates ``v`` at the loop's bound.
    """
    from cartpole_mj.plant.snf import SNFPlant

    frac = 1.0 - math.exp(-control_period / tau) if tau > 0.0 else 1.0

    class _MotorSNF(SNFPlant):
        def step(self, v_bar: Any, v: Any) -> Any:
            u = self._x[3]
            a = np.clip((np.asarray(v_bar, dtype=float) - u) * (frac / control_period), -a_motor, a_motor)
            return super().step(v_bar, a)

    return _MotorSNF(physical, control_period, substeps, limits, batch_size=batch_size)


class _RunReducer:
    """A recorder for :func:`~cartpole_mj.simulation.loop.run_loop` that keeps, instead of the rows,
    what the basin estimate reads from them: whether each run stayed inside (``|theta| < theta_max``
    and ``|x_c| < track`` at every row), the largest ``e^T P e`` and ``|theta|`` of each run, and the
    last row's state.

    Each row is reduced as it arrives, with the same element-wise arithmetic that the recorded
    columns got (:func:`~cartpole_mj.core._math.wrap_angle`, :func:`quadratic_form`, ``abs``; a max and
    an all are exact), so the results are bit for bit those of recording the ``(n + 1, B)`` columns
    and reducing them (tested), without the ``(n + 1) x 11 x B`` floats (135 MB for the robust
    preset's 256 runs of 6 s) and the cost of packing them (issue 25: about half the estimate's CPU).
    """

    __slots__ = ("P", "final", "inside", "peak", "peak_theta", "theta_max", "track")

    def __init__(self, P: np.ndarray, theta_max: float, track: float) -> None:
        self.P, self.theta_max, self.track = P, theta_max, track
        self.inside: Any = True
        self.peak: Any = None
        self.peak_theta: Any = None
        self.final: tuple[Any, Any, Any, Any] | None = None

    def with_true_state(self) -> None:
        """Rows may carry the true state after the measured columns: only the measured are read."""

    def append(self, row: tuple[Any, ...]) -> None:
        """Reduce one row (:data:`~cartpole_mj.simulation.trajectory.RECORDED` order)."""
        theta, x_c, theta_dot, x_c_dot, x_c_ref = row[1], row[2], row[3], row[4], row[10]
        x_c = np.asarray(x_c, dtype=float)
        wrapped = wrap_angle(theta)
        abs_theta = np.abs(wrapped)
        self.inside = self.inside & (abs_theta < self.theta_max) & (np.abs(x_c) < self.track)
        q = quadratic_form(self.P, (wrapped, x_c - np.asarray(x_c_ref, dtype=float),
                                    np.asarray(theta_dot, dtype=float), np.asarray(x_c_dot, dtype=float)))
        # np.maximum propagates NaN as np.max over the column does
        self.peak = q if self.peak is None else np.maximum(self.peak, q)
        self.peak_theta = abs_theta if self.peak_theta is None else np.maximum(self.peak_theta, abs_theta)
        self.final = (theta, x_c, theta_dot, x_c_dot)


def _simulate_snf(law: Any, physical: Physical, x0: np.ndarray, ref: np.ndarray, duration: float,
                  control_period: float, limits: tuple[float, float], delay_steps: int,
                  theta_max: float, track: float, P: np.ndarray, motor: tuple[float, float] | None = None,
                  record: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stabiliser-only runs on the SNF, all samples at once: ``(final states (4, B), stayed_inside,
    peaks)`` with ``peaks`` = (largest ``e^T P e``, largest ``|theta|``) of each run, shape ``(2, B)``.

    The one loop (:func:`~cartpole_mj.simulation.loop.run_loop`) on an
    :class:`~cartpole_mj.plant.snf.SNFPlant`
    of ``B`` runs (RK4, :data:`SNF_SUBSTEPS` per period), the command delayed by ``delay_steps``
    periods (:class:`~cartpole_mj.plant.sensing.DelayedPlant`), the law behind the integrator. The rows
    are reduced as they come (:class:`_RunReducer`); ``record=True``: recorded, then reduced (the
    reference the reducer is tested against: the same numbers, bit for bit).
    """
    from cartpole_mj.blocks.scheme import ControlScheme
    from cartpole_mj.blocks.selector import Selector
    from cartpole_mj.core.reference import Schedule, StackedSchedule
    from cartpole_mj.plant.sensing import wrap_plant
    from cartpole_mj.plant.snf import SNFPlant
    from cartpole_mj.simulation.loop import run_loop

    n = x0.shape[0]
    cmd_limits = CommandLimits(limits[0], limits[1])
    plant = (SNFPlant(physical, control_period, SNF_SUBSTEPS, cmd_limits, batch_size=n) if motor is None
             else motor_limited_snf(physical, control_period, SNF_SUBSTEPS, cmd_limits, n, *motor))
    plant = wrap_plant(plant, delay_s=[delay_steps * control_period] * n)
    one = ControlScheme(law, law, Selector(), control_period, cmd_limits, physical.l, "stabilizer")
    scheme = ControlScheme.stacked([one] * n, [physical.l] * n)
    refs = StackedSchedule([Schedule((0.0,), (float(r),)) for r in ref])
    x0s = ExplicitState(*(x0[:, i] for i in range(4)))
    with np.errstate(all="ignore"):
        if not record:
            red = _RunReducer(P, theta_max, track)
            run_loop(plant, scheme, x0s, duration, refs, recorder=red)  # type: ignore[arg-type]
            assert red.final is not None
            finals = np.vstack([np.asarray(c, dtype=float) for c in red.final])
            inside = np.broadcast_to(np.asarray(red.inside, dtype=bool), (n,)).copy()
            return finals, inside, np.vstack([red.peak, red.peak_theta])
        c = run_loop(plant, scheme, x0s, duration, refs).columns()
        wrapped = wrap_angle(c["theta"])
        inside = np.all((np.abs(wrapped) < theta_max) & (np.abs(c["x_c"]) < track), axis=0)
        peak = np.max(quadratic_form(P, (wrapped, c["x_c"] - c["x_c_ref"], c["theta_dot"], c["x_c_dot"])),
                      axis=0)
        peak_theta = np.max(np.abs(wrapped), axis=0)
    finals = np.vstack([c["theta"][-1], c["x_c"][-1], c["theta_dot"][-1], c["x_c_dot"][-1]])
    return finals, inside, np.vstack([peak, peak_theta])


SampleRunner = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""Runs the stabiliser alone from the rows of ``x0`` (``(B, 4)``) with references ``ref``; returns
``(final states (4, B), stayed_inside (B,), peaks (2, B))`` as :func:`_simulate_snf` does. The
MuJoCo runner is built by the composition layer (:func:`cartpole_mj.compose.basin.mujoco_runner`)."""


def run_samples(law: Any, runner: SampleRunner | None, params: PlantParams, nominal: Physical,
                x0: np.ndarray, ref: np.ndarray, duration: float, control_period: float,
                delay_ms: float, theta_max: float, P: np.ndarray,
                motor: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Stabiliser-only runs from the rows of ``x0`` (``(B, 4)``) with references ``ref``.

    ``runner`` None: the nominal SNF of ``nominal`` with the command limits of ``params`` (``motor =
    (a_motor, tau)``: its cart behind the saturated velocity loop of :func:`motor_limited_snf`).
    Returns ``(converged, peaks)``: the convergence verdict of the module docstring (step 3) and,
    shape ``(2, B)``, the largest ``e^T P e`` and the largest ``|theta|`` along each run.
    """
    if runner is None:
        steps = round(delay_ms * 1e-3 / control_period)
        finals, inside, peak = _simulate_snf(law, nominal, x0, ref, duration, control_period,
                                             (params.velocity_limit, params.acceleration_limit),
                                             steps, theta_max, params.track_half_length, P, motor)
    else:
        finals, inside, peak = runner(x0, ref)
    with np.errstate(all="ignore"):
        ok = (inside & (np.abs(wrap_angle(finals[0])) < CONVERGED_THETA)
              & (np.abs(finals[1] - ref) < CONVERGED_X) & (np.abs(finals[2]) < CONVERGED_THETA_DOT))
    return ok, peak


def estimate_basin(law: Any, P: Any, *, name: str, plant: str = "snf",
                   runner: SampleRunner | None = None, plant_params: PlantParams | None = None,
                   nominal: Physical | None = None, lyapunov: str = "quadratic", samples: int = 256,
                   seed: int = 0, c_max: float | None = None, ref_range: float = 0.3,
                   duration: float = 8.0, control_period: float = 0.001, delay_ms: float = 0.0,
                   margin: float = 0.8, motor: tuple[float, float] | None = None) -> BasinEstimate:
    """Estimate the region of attraction of ``law`` (module docstring).

    An analysis of a system: it takes the law object and its quadratic form ``P``, not names
    (:func:`cartpole_mj.compose.basin.estimate_basin` is the same by name).

    Parameters
    ----------
    law : Controller
        The stabiliser (a pure law of :mod:`cartpole_mj.controllers`).
    P : array_like, shape (4, 4)
        The Riccati solution of the LQR design the law is matched to (4.34)-(4.37).
    name : str
        The stabiliser's name, recorded in the estimate.
    plant : {"snf", "mujoco"}
        Where the samples are simulated (recorded). The SNF uses ``nominal`` and the plant's command
        limits; any other plant needs ``runner``.
    runner : callable, optional
        :data:`SampleRunner` for ``plant`` (None: the built-in nominal SNF).
    plant_params : PlantParams, optional
        The MuJoCo plant (default :class:`PlantParams` ``()``); its limits also bound the SNF runs.
    nominal : Physical, optional
        Design pendulum (default: the plant's ``nominal()``).
    lyapunov : {"quadratic", "storage"}
        The function whose level is estimated.
    samples, seed : int
        Number of seeded samples.
    c_max : float, optional
        Largest sampled level of ``e^T P e``; default ``4 theta_max^2 / (P^-1)_11``, four times the
        level whose ellipsoid touches ``|theta| = theta_max``, widened by :data:`EXPANSION` (at most
        :data:`MAX_EXPANSIONS` times, with fresh samples) while no candidate fails.
    ref_range : float
        References ``x_c*`` are uniform in ``[-ref_range, ref_range]`` [m].
    duration, control_period : float
        Length of each run and ``Ts`` [s].
    delay_ms : float
        Actuation delay (a whole number of periods).
    margin : float
        Safety factor in ``(0, 1]``: ``certified = margin * level``.
    motor : (float, float), optional
        ``(a_motor, tau)``: on the SNF, the cart follows ``v_bar`` through a velocity loop of time
        constant ``tau`` [s] whose acceleration saturates at ``a_motor`` [m/s^2]
        (:func:`motor_limited_snf`; a weak drive, issue 23). None: the cart follows ``v``.
    """
    if plant not in BASIN_PLANTS:
        raise ParameterError("plant", f"must be one of {', '.join(BASIN_PLANTS)}, got {plant!r}")
    if lyapunov not in LYAPUNOV_KINDS:
        raise ParameterError("lyapunov", f"must be one of {', '.join(LYAPUNOV_KINDS)}, got {lyapunov!r}")
    if not (isinstance(samples, int) and samples >= 1):
        raise ParameterError("samples", f"must be an integer >= 1, got {samples!r}")
    if not (0.0 < margin <= 1.0):
        raise ParameterError("margin", f"must be in (0, 1], got {margin!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError("duration", f"must be > 0, got {duration!r}")
    if not (math.isfinite(ref_range) and ref_range >= 0):
        raise ParameterError("ref_range", f"must be >= 0, got {ref_range!r}")
    params = plant_params or PlantParams()
    if ref_range >= params.track_half_length:
        raise ParameterError("ref_range", "must be inside the track")
    nominal = nominal or params.nominal()
    if plant != "snf" and runner is None:
        raise ParameterError("plant", f"the {plant!r} plant needs a sample runner")
    P = np.asarray(P, dtype=float)
    theta_max = theta_max_for(law)
    if c_max is not None and not (math.isfinite(c_max) and c_max > 0):
        raise ParameterError("c_max", f"must be > 0, got {c_max!r}")
    steps = round(delay_ms * 1e-3 / control_period)
    if delay_ms < 0 or abs(steps * control_period - delay_ms * 1e-3) > 1e-9:
        raise ParameterError("delay_ms", f"must be a whole number of control periods >= 0, got {delay_ms!r}")

    auto = c_max is None
    if c_max is None:
        c_max = C_MAX_FACTOR * theta_max ** 2 / float(np.linalg.inv(P)[0, 0])
    for attempt in range(MAX_EXPANSIONS + 1):
        # a default range in which no candidate failed only bounds the level from below: widen it
        words = [seed, 0xBA51] if attempt == 0 else [seed, 0xBA51, attempt]
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(words)))
        e, ref = _draw(P, samples, c_max, ref_range, rng)
        x0 = e.copy()
        x0[:, 1] += ref
        vmax = params.velocity_limit
        x0[:, 3] = np.clip(x0[:, 3], -0.999 * vmax, 0.999 * vmax)
        ok, peaks = run_samples(law, None if plant == "snf" else runner, params, nominal, x0, ref,
                                duration, control_period, delay_ms, theta_max, P, motor)
        peak, peak_theta = peaks
        x0s = ExplicitState(x0[:, 0], x0[:, 1], x0[:, 2], x0[:, 3])
        V = np.asarray(lyapunov_values(lyapunov, P, law, x0s, ref, nominal.l), dtype=float)
        # the selector never enters beyond theta_max, so only samples inside it are candidates
        candidate = np.abs(wrap_angle(x0[:, 0])) < theta_max
        failed = V[candidate & ~ok]
        if failed.size or not auto or attempt == MAX_EXPANSIONS:
            break
        c_max *= EXPANSION
    if not candidate.any():
        raise ParameterError("samples", f"none of the {samples} sampled starts lies inside |theta| < "
                             f"theta_max = {theta_max:.3f} rad, so no level can be estimated; use more "
                             "samples")
    level = float(failed.min()) if failed.size else float(V[candidate].max())
    # exit level: the largest quadratic level that the converging trajectories from inside the
    # certified level reach on their way in (leaving only above it means the catch really failed)
    Vq = np.asarray(quadratic_form(P, (wrap_angle(x0[:, 0]), e[:, 1], x0[:, 2], x0[:, 3])), dtype=float)
    inner = candidate & ok & (margin * level >= V)
    reach = float(peak[inner].max()) if inner.any() else float("nan")
    cols = {"theta": x0[:, 0], "x_c": x0[:, 1], "theta_dot": x0[:, 2], "x_c_dot": x0[:, 3],
            "x_c_ref": ref, "V": V, "peak_quadratic": peak, "peak_theta": peak_theta,
            "converged": ok.astype(float)}
    return BasinEstimate(
        stabilizer=name, lyapunov=lyapunov, plant=plant,
        P=tuple(tuple(float(c) for c in row) for row in P), level=level,
        sample_bound=not bool(failed.size), certified=margin * level,
        margin=margin, theta_max=theta_max, exit_level=max(reach, float(Vq[inner].max()))
        if inner.any() else float("nan"), c_max=float(c_max), n_samples=samples,
        n_converged=int(ok.sum()), seed=seed, duration=duration, delay_ms=delay_ms,
        plant_params=asdict(params) if plant == "mujoco" else None,
        samples={k: [float(v) for v in a] for k, a in cols.items()})
