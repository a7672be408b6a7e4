"""System identification: fit plant parameters to recordings by least squares over MuJoCo rollouts.

Issue 11 item 3. The residual is the replay yardstick (:mod:`cartpole_mj.sysid.replay`) made smooth: each
recording is cut into short windows; each window starts the batch MuJoCo plant from the recording's
(free, fitted) start state, applies the recorded ``v_bar`` open loop and compares
predicted with recorded ``theta`` and ``x_c`` (positions only: a rig's encoders). The plant
parameters are fitted in log space (all are positive) with :func:`scipy.optimize.least_squares`
(``trf``); the per-window start states (positions and velocities, started from the recording
and a Savitzky-Golay derivative) are nuisance parameters, each touching only its own window's rows, so a
Jacobian sparsity pattern makes them cost four rollouts in all; they absorb the noise and
quantisation of the start sample (fixed noisy start positions bias the dry friction by 10-30 %).
An actuation delay is a 1-D scan over whole
control periods (one fit per candidate, the smallest cost wins).

Scale: motion is unchanged when every mass, force and damping is multiplied by one constant, so the
cart mass ``m_c`` stays at its base value (weigh the cart) and the rest is identified relative to it.

Confidence intervals come from the Jacobian at the optimum: ``cov = (J^T J)^-1 s^2`` with ``s^2`` the
residual variance, taken for the plant block (the start states marginalised); 95 % intervals
``exp(log p +- 1.96 sigma)``. They assume white residuals and so are optimistic under model error.

Why not :mod:`mujoco.sysid`: it fits one MuJoCo model's fields from sensor data, but our parameters
are :class:`~cartpole_mj.core.params.PlantParams` fields that are built into the model through ``MjSpec``
(e.g. ``r1`` scales with ``m_p``, the PI loop and the delays are structural), so scipy over the
project's own batch rollouts reuses the one plant definition with the least code.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.schema.core import whole_multiple
from cartpole_mj.simulation.rollout import open_loop_rollout
from cartpole_mj.sysid.recording import check_recording, count_windows, noise_floor

__all__ = ["DEFAULT_FIT", "FITTABLE", "POOR_RATIO", "Identification", "check_identify", "identify",
           "split_recording"]

DEFAULT_FIT = ("m_p", "r1", "r2", "hinge_friction", "rail_friction", "kv")
"""Fields fitted by default (``m_c`` is the scale, see the module docstring)."""
FITTABLE = ("m_p", "m_rod", "r1", "r2", "hinge_friction", "rail_friction", "kv", "ki", "force_limit")
"""Fields ``--fit`` accepts (plus ``actuation_delay``, scanned)."""
_START = {"m_rod": 0.02, "hinge_friction": 1e-3, "rail_friction": 0.05, "r2": 0.1, "r1": 1e-3, "ki": 100.0}
"""Start values for fields whose base value is 0 (log space cannot start at 0)."""
_KI_STARTS = (1.0, 10.0, 100.0)
"""Multi-start of ``ki`` [1/s x the kv start]: integral corners of 1, 10 and 100 rad/s."""
_FORCE_STARTS = (0.5, 1.0)
"""Multi-start of ``force_limit`` [x the force the recording implies]."""
POOR_RATIO = 3.0
"""A fit is ``"poor"`` when its residual RMS exceeds this many times the recording's noise floor
(:func:`cartpole_mj.sysid.recording.noise_floor`) in ``theta`` or ``x_c``. A right model leaves only the
measurement noise, a ratio near 1 (1.02-1.09 measured: the hidden plant of ``tests/sysid/test_identify.py``,
the independent MJCF fitted with its delay); 3 means a model error whose variance is 8 times the
noise's. Measured structural mismatches: a P loop fitted to a PI drive 3.9, 4 unmodelled delay
periods 6.5, the independent MJCF fitted without its delay 8.8."""
_X_WEIGHT = 10.0
"""x_c residuals [m] are multiplied by this to weigh them against theta [rad]."""


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    params : the identified plant (base plant with the fitted fields replaced).
    estimates, ci_low, ci_high, rel_sigma : per fitted field: value, 95 % interval, sigma / value.
    rms_theta, rms_x_c : residual RMS at the optimum [rad], [m] (fitting windows).
    windows, window : number and length [s] of the fitting windows; control_period [s].
    delay_scan : ``{periods: cost}`` of the actuation-delay scan (empty without it).
    window_rms_theta, window_rms_x_c : residual RMS of each fitting window [rad], [m] (a window far
        above the others points at an event the model lacks, e.g. an end stop or a slipping belt).
    """

    params: PlantParams
    estimates: dict[str, float]
    ci_low: dict[str, float]
    ci_high: dict[str, float]
    rel_sigma: dict[str, float]
    rms_theta: float
    rms_x_c: float
    windows: int
    window: float
    control_period: float
    delay_scan: dict[int, float]
    window_rms_theta: tuple[float, ...] = ()
    window_rms_x_c: tuple[float, ...] = ()
    noise_theta: float = float("nan")
    noise_x_c: float = float("nan")
    unidentifiable: tuple[str, ...] = ()
    """Fitted fields the recordings cannot tell (their interval is unbounded: null in JSON)."""

    @property
    def noise_ratio(self) -> float:
        """The larger of ``rms_theta / noise_theta`` and ``rms_x_c / noise_x_c`` (see :data:`POOR_RATIO`)."""
        return max(self.rms_theta / self.noise_theta, self.rms_x_c / self.noise_x_c)

    @property
    def verdict(self) -> str:
        """``"good"`` or ``"poor"`` (:attr:`noise_ratio` above :data:`POOR_RATIO`, or not finite, or a
        fitted field the recordings cannot tell: :attr:`unidentifiable`)."""
        r = self.noise_ratio
        return "good" if math.isfinite(r) and r <= POOR_RATIO and not self.unidentifiable else "poor"

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary; ``estimates`` are under the plant file's field names."""
        est = dict(self.estimates)
        if self.delay_scan:
            est["actuation_delay"] = self.params.actuation_delay
        return {"estimates": est, "ci95": {k: [self.ci_low[k], self.ci_high[k]] for k in self.ci_low},
                "rel_sigma": self.rel_sigma, "rms_theta": self.rms_theta, "rms_x_c": self.rms_x_c,
                "windows": self.windows, "window": self.window, "control_period": self.control_period,
                "delay_scan": {str(k): v for k, v in self.delay_scan.items()},
                "inner_loop": self.params.inner_loop,
                "window_rms_theta": list(self.window_rms_theta), "window_rms_x_c": list(self.window_rms_x_c),
                "noise_floor": {"theta": self.noise_theta, "x_c": self.noise_x_c},
                "noise_ratio": self.noise_ratio, "poor_ratio": POOR_RATIO, "verdict": self.verdict,
                "unidentifiable": list(self.unidentifiable)}


def split_recording(cols: dict[str, np.ndarray], fraction: float = 0.75) -> tuple[dict, dict]:
    """The first ``fraction`` of a recording (for fitting) and the rest (held out)."""
    n = len(cols["t"])
    k = int(n * fraction)
    head = {c: v[:k + 1] for c, v in cols.items()}
    tail = {c: v[k:] for c, v in cols.items()}
    tail["t"] = tail["t"] - tail["t"][0]
    return head, tail


@dataclass
class _Windows:
    ts: float
    n: int
    lead: int  # commands kept before each window start (the longest delay scanned, in periods)
    theta0: np.ndarray
    x0: np.ndarray
    w0: np.ndarray
    v0: np.ndarray
    hist: np.ndarray  # (W, lead + n): v_bar from lead periods before the start to the window's end
    theta: np.ndarray  # (W, n) recorded one period after each command
    x: np.ndarray
    e0: np.ndarray  # PI integral state at each start, rebuilt with the base plant (a start value)

    def cmd(self, delay: int) -> np.ndarray:
        """``(W, n)`` commands acting in each period for an actuation delay of ``delay`` periods."""
        return self.hist[:, self.lead - delay:self.lead - delay + self.n]


def _windows(recordings: list[dict[str, np.ndarray]], window: float, lead: int = 0,
             base: PlantParams | None = None) -> _Windows:
    from cartpole_mj.sysid.replay import estimate_velocity, pi_integral

    parts = []
    ts_all = set()
    for cols in recordings:
        info = check_recording(cols, base)
        ts, rows = info.control_period, info.rows
        ts_all.add(ts)
        if round(window / ts) < 2:
            raise ParameterError("window", f"{window!r} s is shorter than two control periods ({ts:g} s)")
        n, count = count_windows(info, window, lead, "a recording")
        starts = lead + np.arange(count) * n
        w = estimate_velocity(cols["theta"][:rows], ts)
        v = estimate_velocity(cols["x_c"][:rows], ts)
        idx = starts[:, None] + np.arange(n)[None, :]
        hist = cols["v_bar"][starts[:, None] - lead + np.arange(lead + n)[None, :]]
        if base is not None and base.inner_loop == "pi":
            e0 = pi_integral(cols, base, ts, _delay_periods(base, ts) or 0)[starts]
        else:
            e0 = np.zeros(count)
        parts.append((cols["theta"][starts], cols["x_c"][starts], w[starts], v[starts], hist,
                      cols["theta"][idx + 1], cols["x_c"][idx + 1], e0, n))
    if len(ts_all) != 1 or len({p[-1] for p in parts}) != 1:
        raise ParameterError("RECORDING", f"recordings have different control periods {sorted(ts_all)}")
    cat = [np.concatenate([p[i] for p in parts]) for i in range(8)]
    return _Windows(ts_all.pop(), parts[0][-1], lead, *cat)


def _delay_periods(params: PlantParams, ts: float) -> int | None:
    """The actuation delay in whole control periods (None: not a whole number of periods)."""
    if not params.actuation_delay:
        return 0
    d = round(params.actuation_delay / ts)
    return d if abs(d * ts - params.actuation_delay) <= 1e-9 * ts else None


def _rollout(params: list[PlantParams], win: _Windows, theta0: np.ndarray, x0: np.ndarray, w0: np.ndarray,
             v0: np.ndarray, integral0: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Open-loop runs of the windows' commands from the given start states.

    An actuation delay of ``d`` whole control periods is applied by feeding the commands of ``d``
    periods earlier to the undelayed plant (the same dynamics: MuJoCo's actuator delay is a pure
    shift of the held control), so each window starts with the commands really in flight.
    ``integral0`` (PI loop): the integral state ``act - x_c`` [m] at each window start (default 0).
    """
    d = _delay_periods(params[0], win.ts)
    if d is not None and d <= win.lead:
        params = [dataclasses.replace(p, actuation_delay=0.0) for p in params]
    else:
        d = 0  # the plant's own delay buffers (they start holding the start velocity)
    return open_loop_rollout(params, win.ts, ExplicitState(theta0, x0, w0, v0), win.cmd(d), integral0)


def _start_values(win: _Windows, base: PlantParams, fit: tuple[str, ...]) -> dict[str, float]:
    """Start values of the fitted fields: the base's, a small positive value where it is 0, and for
    ``force_limit`` the largest force the recording implies (mass x the peak cart acceleration of a
    Savitzky-Golay second derivative, plus the base's rail friction): a limit far above every force
    in the data has no gradient, so starting there would never move."""
    from scipy.signal import savgol_filter

    start = {f: getattr(base, f) or _START.get(f, 1.0) for f in fit}
    if "force_limit" in fit:
        k = min(31, win.n - (1 - win.n % 2))
        acc = savgol_filter(win.x, k, 3, deriv=2, delta=win.ts, axis=1)[:, k // 2:-(k // 2) or None]
        vel = savgol_filter(win.x, k, 3, deriv=1, delta=win.ts, axis=1)[:, k // 2:-(k // 2) or None]
        need = (base.m_c + base.m_p + base.m_rod) * np.abs(acc) + base.rail_friction + base.r2 * np.abs(vel)
        start["force_limit"] = float(np.clip(need.max(), 1e-2, base.force_limit))
    return start


def _multi_starts(start: dict[str, float], fit: tuple[str, ...]) -> list[dict[str, float]]:
    """Start points of the inner loop's fields: ``ki`` at integral corners :data:`_KI_STARTS` x the
    kv start (unknown within decades), ``force_limit`` at :data:`_FORCE_STARTS` x the force the
    recording implies (that peak is inflated by the noise of a second derivative; a limit below
    it binds, so it has a gradient)."""
    ki = [{"ki": f * start.get("kv", 1.0)} for f in _KI_STARTS] if "ki" in fit else [{}]
    fl = [{"force_limit": f * start["force_limit"]} for f in _FORCE_STARTS] if "force_limit" in fit else [{}]
    return [{**a, **b} for a in ki for b in fl]


def _fit(win: _Windows, base: PlantParams, fit: tuple[str, ...], max_nfev: int = 100,
         z0: np.ndarray | None = None,
         start: dict[str, float] | None = None) -> tuple[Any, PlantParams, np.ndarray]:
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    nw, n, p = len(win.theta0), win.n, len(fit)
    pi = base.inner_loop == "pi" or "ki" in fit
    ns = 5 if pi else 4  # per-window start unknowns: theta, x_c, theta_dot, x_c_dot (+ PI integral)
    if z0 is None:
        start = {**_start_values(win, base, fit), **(start or {})}
        z0 = np.concatenate([np.log([start[f] for f in fit]), win.theta0, win.x0, win.w0, win.v0]
                            + ([win.e0] if pi else []))

    def unpack(z: np.ndarray) -> PlantParams:
        try:
            values = {f: float(math.exp(zi)) for f, zi in zip(fit, z[:p], strict=True)}
            if "ki" in values and base.inner_loop == "p":
                values["inner_loop"] = "pi"
            return dataclasses.replace(base, **values)
        except (ParameterError, OverflowError):  # outside a range: a large residual steers the solver back
            return None  # type: ignore[return-value]

    def residual(z: np.ndarray) -> np.ndarray:
        params = unpack(z)
        if params is None:
            return np.full(2 * nw * n, 1e3)
        th, xc = _rollout([params] * nw, win, *(z[p + i * nw:p + (i + 1) * nw] for i in range(ns)))
        r = np.concatenate([(th - win.theta).ravel(), _X_WEIGHT * (xc - win.x).ravel()])
        return np.where(np.isfinite(r), r, 1e3)

    sp = lil_matrix((2 * nw * n, p + ns * nw), dtype=int)
    sp[:, :p] = 1
    for j in range(nw):
        for block in (0, nw * n):
            for i in range(ns):
                sp[block + j * n: block + (j + 1) * n, p + i * nw + j] = 1
    sol = least_squares(residual, z0, jac_sparsity=sp, method="trf", x_scale="jac",
                        diff_step=1e-4, max_nfev=max_nfev)
    return sol, unpack(sol.x), residual(sol.x)


def _check(recordings: list[dict[str, np.ndarray]], base: PlantParams, fit: tuple[str, ...], window: float,
           delay_periods: tuple[int, ...]) -> tuple[_Windows, list]:
    for f in fit:
        if f not in FITTABLE:
            raise ParameterError("fit", f"{f!r} is not a fittable field ({', '.join(FITTABLE)})")
    if not fit:
        raise ParameterError("fit", "no field to fit")
    if not recordings:
        raise ParameterError("RECORDING", "no recording")
    infos = [check_recording(c, base) for c in recordings]
    for i, (cols, info) in enumerate(zip(recordings, infos, strict=True)):
        _check_excited(cols, info.rows, i)
    ts = infos[0].control_period
    own = _delay_periods(base, ts)
    lead = max(delay_periods or (own or 0,))
    win = _windows(recordings, window, lead, base)
    if whole_multiple(win.ts, base.timestep) is None:
        raise ParameterError("timestep", f"the recordings' control period {win.ts:g} s is not a whole "
                             f"multiple of the plant's physics timestep {base.timestep!r} s")
    return win, infos


IDENTIFIABLE_RCOND = 1e-9
"""Directions of the fit whose singular value of the Jacobian is below this fraction of the largest
are not seen by the data; a fitted field that loads on them is *unidentifiable*."""


def _sigmas(J: np.ndarray, s2: float, p: int, fit: tuple[str, ...]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Standard deviations of the first ``p`` (log) parameters and the unidentifiable fitted fields
    (infinite sigma: the data cannot tell their value)."""
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    small = sv < IDENTIFIABLE_RCOND * (sv[0] if sv.size and sv[0] > 0 else 1.0)
    cov = (vt[~small].T / sv[~small] ** 2) @ vt[~small] * s2
    sig = np.sqrt(np.clip(np.diag(cov)[:p], 0.0, None))
    blind = np.sum(vt[small, :p] ** 2, axis=0) if small.any() else np.zeros(p)
    bad = tuple(f for f, w in zip(fit, blind, strict=True) if w > 1e-3)
    sig = np.where(blind > 1e-3, np.inf, sig)
    return sig, bad


EXCITATION_FACTOR = 10.0
"""A recording is *excited* when ``x_c`` or ``theta`` spans at least this many noise floors and the
command ``v_bar`` varies: below that no parameter of the model can be seen in the data."""


def _check_excited(cols: dict[str, np.ndarray], rows: int, index: int) -> None:
    """Refuse a recording in which nothing moved above the noise floor (no information to fit)."""
    spans = {}
    for c in ("theta", "x_c"):
        x = np.asarray(cols[c][:rows], dtype=float)
        spans[c] = (float(np.ptp(x)), noise_floor(x, c)["floor"])
    v = np.asarray(cols["v_bar"][:rows], dtype=float)
    v = v[np.isfinite(v)]
    moved = any(span >= EXCITATION_FACTOR * floor for span, floor in spans.values())
    if not moved or v.size == 0 or float(np.ptp(v)) == 0.0:
        what = ", ".join(f"{c} spans {span:.3g} (noise floor {floor:.3g})" for c, (span, floor) in
        spans.items())
        raise ParameterError("RECORDING", f"recording {index}: no excitation ({what}; v_bar "
                             f"{'constant' if v.size and float(np.ptp(v)) == 0.0 else 'varies'}): nothing "
                             "to identify; record an excitation first (cartpole-mj excite)")


def check_identify(recordings: list[dict[str, np.ndarray]], base: PlantParams | None = None,
                   fit: tuple[str, ...] = DEFAULT_FIT, window: float = 0.5,
                   delay_periods: tuple[int, ...] = ()) -> None:
    """Raise the input error :func:`identify` would raise on these arguments, without any fit
    (the recordings' physical sense, :func:`cartpole_mj.sysid.recording.check_recording`, and their
    length against ``window`` and the delay lead)."""
    _check(recordings, base or PlantParams(), fit, window, delay_periods)


def identify(recordings: list[dict[str, np.ndarray]], base: PlantParams | None = None,
             fit: tuple[str, ...] = DEFAULT_FIT, window: float = 0.5,
             delay_periods: tuple[int, ...] = (), max_nfev: int = 100) -> Identification:
    """Fit the fields ``fit`` of ``base`` to the recordings (positions and ``v_bar`` only).

    Parameters
    ----------
    recordings : column dicts (:func:`cartpole_mj.sysid.replay.load_recording`), same control period.
    base : the plant whose other fields stay (default :class:`PlantParams` ``()``).
    fit : fields to fit (:data:`FITTABLE`).
    window : fitting window [s] (short: open-loop predictions of a swinging pendulum diverge).
    delay_periods : candidate actuation delays in control periods (empty: keep the base's).
    max_nfev : bound on residual evaluations per fit.
    """
    base = base or PlantParams()
    win, infos = _check(recordings, base, fit, window, delay_periods)
    scan: dict[int, float] = {}
    best = None
    first = None
    starts = _multi_starts(_start_values(win, base, fit), fit)
    for s0 in starts if len(starts) > 1 else ():  # a quarter of the evaluations each, the best goes on
        sol = _fit(win, base, fit, max(10, max_nfev // 4), start=s0)[0]
        if first is None or sol.cost < first.cost:
            first = sol
    full = set()
    scanning = len(delay_periods) > 1
    for d in delay_periods or (None,):
        b = base if d is None else dataclasses.replace(base, actuation_delay=d * win.ts)
        # scanning: every candidate starts from the same start values with a quarter of the
        # evaluations and the winner is refined below. (Warm starts from the best candidate so far
        # were trapped: a slow inner loop without delay mimics a fast one with delay, measured on
        # the independent model: every mass and kv -77 %, delay 2 periods short.)
        sol, params, r = _fit(win, b, fit, max(10, max_nfev // 4) if scanning else max_nfev,
                              None if first is None else first.x)
        if not scanning:
            full.add(d)
        if d is not None:
            scan[d] = float(sol.cost)
        if best is None or sol.cost < best[0].cost:
            best = (sol, params, r, d)
    if best[3] not in full:  # type: ignore[index]
        d = best[3]  # type: ignore[index]
        sol, params, r = _fit(win, dataclasses.replace(base, actuation_delay=d * win.ts), fit, max_nfev,
                              best[0].x)  # type: ignore[index]
        scan[d] = min(scan[d], float(sol.cost))
        if sol.cost <= best[0].cost:  # type: ignore[index]
            best = (sol, params, r, d)
    sol, params, r, _ = best  # type: ignore[misc]
    p = len(fit)
    J = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    dof = max(1, len(r) - J.shape[1])
    floors = {c: float(np.sqrt(np.mean([noise_floor(rec[c][:i.rows], c)["floor"] ** 2
                                         for rec, i in zip(recordings, infos, strict=True)])))
              for c in ("theta", "x_c")}
    # the residual variance is never taken below the measurement noise's (a noise-free recording
    # would otherwise certify any fit as exact)
    noise_var = 0.5 * (floors["theta"] ** 2 + (_X_WEIGHT * floors["x_c"]) ** 2)
    s2 = max(float(r @ r) / dof, noise_var)
    sig, unidentifiable = _sigmas(J, s2, p, fit)
    est = {f: getattr(params, f) for f in fit}
    lo = {f: est[f] * math.exp(-1.96 * s) for f, s in zip(fit, sig, strict=True)}
    hi = {f: est[f] * math.exp(1.96 * s) for f, s in zip(fit, sig, strict=True)}
    half = len(r) // 2
    per_th = np.sqrt(np.mean(r[:half].reshape(-1, win.n) ** 2, axis=1))
    per_x = np.sqrt(np.mean((r[half:] / _X_WEIGHT).reshape(-1, win.n) ** 2, axis=1))
    return Identification(params, est, lo, hi, {f: float(s) for f, s in zip(fit, sig, strict=True)},
                          float(np.sqrt(np.mean(r[:half] ** 2))),
                          float(np.sqrt(np.mean((r[half:] / _X_WEIGHT) ** 2))),
                          len(win.theta0), win.n * win.ts, win.ts, scan,
                          tuple(per_th.tolist()), tuple(per_x.tolist()), floors["theta"], floors["x_c"],
                          unidentifiable)
