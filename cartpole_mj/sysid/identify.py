"""System identification: fit plant parameters to recordings by least squares over MuJoCo rollouts.

Issue 11 item 3, made right with its defaults and fast by issue 22. The residual is the replay
yardstick (:mod:`cartpole_mj.sysid.replay`) made smooth: each recording is cut into short windows;
each window starts the MuJoCo plant from the recording's (free, fitted) start state, applies the
recorded ``v_bar`` open loop and compares predicted with recorded ``theta`` and ``x_c`` (positions
only: a rig's encoders), each divided by its noise floor (:func:`~cartpole_mj.sysid.recording.noise_floor`),
so that a right model leaves a whitened residual of unit variance.

Unknowns: the fitted :class:`PlantParams` fields (linear, scaled by their start values, bounded
below by 0 or PlantParams' range: a friction that is truly 0 has a finite interval) and per window
its start state (theta, x_c, their rates, and the PI integral: nuisance parameters that absorb the
noise and quantisation of the start sample). Solver: :func:`scipy.optimize.least_squares` (``trf``)
with a Jacobian of forward differences in which every perturbed run (each fitted field on every
window, each window's start state in its own run) is one batch of one
:func:`~cartpole_mj.simulation.rollout.fast_open_loop_rollout` call (``mujoco.rollout``, multi-threaded;
the PI loop keeps the batch plant, whose anti-windup acts between periods).

Defaults (``fit=None``): :data:`DEFAULT_FIT` (+ ``ki`` with a PI loop) and the actuation delay
scanned over ``0 .. max_delay`` in physics timesteps. Start: :mod:`cartpole_mj.sysid.linear` (least
squares of the equations of motion on filtered positions, one start per candidate delay). Delay: the
candidates' starts ranked by one rollout each, short fits of the best :data:`SCAN_KEEP` on
:data:`SCAN_WINDOWS` windows (walking on while a neighbour of the best is untried), the winner
refined on every window and its two neighbours refitted there too. Structure (P or PI loop): the
linear start fits the cart's equation with both; the one it prefers (:data:`PI_LINEAR_RATIO`) is
searched first, each with its own delay scan and starts (``ki`` from the integral regressor), the
other too when the first leaves more than :data:`PI_TRY_RATIO` x the noise: its delay scan on the
same scan windows, then, unless it leaves more than :data:`STRUCTURE_SCAN_RATIO` x the first's RSS
there (decided: not fitted further), its fit on every window, the smaller BIC kept. Fits that only
compete (the scan's, the force limit's second start, the neighbours) stop once decided behind
(:data:`STOP_EARLY`). PI windows run through ``mujoco.rollout`` where the anti-windup clamp does not
act (:data:`FAST_PI_ROLLOUT`).
``force_limit``: when the linear start finds the drive saturated (:data:`SATURATION_MIN`), the
saturated rows (its :attr:`~cartpole_mj.sysid.linear.LinearFit.saturated_rows`, padded by
:data:`SATURATION_PAD`) are left out of the fit (windows moved off them and cut before them,
:func:`_windows`) and the limit is fitted alone on the windows that hold them, every other field
held (:func:`_force_alone`; its residual joins the verdict, :attr:`Identification.saturated_ratio`);
with fewer than :data:`MIN_CLEAN_WINDOWS` windows clear of the limit it is fitted jointly on every
window (:data:`SATURATED_WINDOWS`). Else it is stated as not identified. The linear algebra runs on
one BLAS thread (:data:`SINGLE_BLAS_THREAD`).
A long recording is fitted on at most :data:`MAX_FIT_STEPS` physics steps of evenly spread windows.

Scale: motion is unchanged when every mass, force and damping is multiplied by one constant, so the
cart mass ``m_c`` stays at its base value (weigh the cart: ``m_c_known``; else the result is
*relative* to ``m_c = 1``) and ``l`` (pivot to tip) is the base's; the identifiable combinations
(:mod:`cartpole_mj.sysid.combinations`) are reported with 95 % intervals (delta method).

Confidence intervals come from the Jacobian at the optimum: ``cov = (J^T J)^-1 s^2`` with ``s^2`` the
whitened residual variance (never below 1, the noise's), taken for the plant block (the start
states marginalised); 95 % intervals ``p +- 1.96 sigma``. They assume white residuals and so are
optimistic under model error.

Why not :mod:`mujoco.sysid`: it fits one MuJoCo model's fields from sensor data, but our parameters
are :class:`~cartpole_mj.core.params.PlantParams` fields that are built into the model through ``MjSpec``
(e.g. ``r1`` scales with ``m_p``, the PI loop and the delays are structural), so scipy over the
project's own rollouts reuses the one plant definition with the least code.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.schema.core import whole_multiple
from cartpole_mj.simulation.rollout import open_loop_rollout
from cartpole_mj.sysid.fit_names import DEFAULT_FIT, FITTABLE, MAX_DELAY, PI_LINEAR_RATIO, POOR_RATIO
from cartpole_mj.sysid.recording import check_recording, count_windows, noise_floor

__all__ = ["DEFAULT_FIT", "FITTABLE", "POOR_RATIO", "Identification", "check_identify", "identify",
           "length_rule", "split_recording"]

MAX_FIT_STEPS = 24_000
"""Physics steps of windows per residual evaluation: a longer recording is fitted on this many evenly
spread windows (24 s of 1-ms steps), so the time of a fit is bounded whatever the recording's length."""
PI_TRY_RATIO = 1.5
"""A P-loop fit leaving more than this many times the noise floor gets a PI fit as well (default fit,
``inner_loop="auto"``); the one with the smaller BIC is kept."""
SATURATION_MIN = 0.002
"""The force limit is fitted when the linear start finds the drive saturated in at least this
fraction of the rows (a limit the recording never reaches cannot be identified)."""
FORCE_UP = 1.25
"""The second start of a fitted force limit, as a multiple of the delay scan's (the linear start's
estimate runs low: the filter's lag and the edges of each saturated run)."""
FORCE_NFEV = 8
"""Evaluations of each force-limit start's short fit on every window."""
FTOL = 1e-5
"""Relative change of the cost (and of the unknowns) at which the solver stops: the cost of a right
model is the noise's, ``N / 2`` (about 1.5e4 for 20 s at 1 kHz); 1e-5 of it is far below the 1.92
that a 95 % profile interval resolves."""
FAST_PI_ROLLOUT = True
"""PI-loop windows of whole-period delays run through
:func:`~cartpole_mj.simulation.rollout.fast_pi_open_loop_rollout` (the same numbers as the batch plant's
period-by-period loop, 1.5-3 x less CPU); False: the batch plant (the benchmark's earlier search)."""
STOP_EARLY = True
"""Stop a fit that only competes (a delay scan's short fit, the force limit's second start, a
neighbour of the best delay) once it is decided to end above the best (:func:`_decided_behind`)."""
STRUCTURE_SCAN_RATIO = 2.0
"""The other loop structure (see :data:`PI_TRY_RATIO`) is fitted on every window only when the best
of its delay scan's short fits leaves less than this many times the RSS of the first structure's
best on the same scan windows (same evaluations each); else the first is kept without that fit (a
structure twice as far from the data on the same windows cannot win the BIC: the criterion is
decided; the output's ``structure.other_loop`` says which)."""
SINGLE_BLAS_THREAD = True
"""Run the fit's linear algebra on one OpenBLAS thread (:mod:`cartpole_mj.sysid.blas_threads`: its
spinning workers made the small SVDs and products of the fit 10-30 x dearer in CPU on a loaded
machine); False: the libraries' default threads (the benchmark's earlier search)."""
SATURATION_PAD = 0.05
"""Rows within this many seconds of a saturated row are left out with it (the linear start's filter
blurs where a saturated run begins and ends by about half its 41-ms window)."""
MIN_CLEAN_WINDOWS = 4
"""Fewest windows clear of the limit for the saturated rows to be left out (else the limit is fitted
jointly on every window, as without :data:`SATURATED_WINDOWS`)."""
FORCE_ALONE_NFEV = 15
"""Evaluations of the force limit's own fit on the saturated windows (one field)."""
SATURATED_WINDOWS = True
"""Where the linear start finds the drive at its force limit (:data:`SATURATION_MIN`), the fit leaves
the saturated rows out (:func:`_saturation_mask`) and fits the limit alone on them after; False: the
limit fitted jointly on every row (before)."""
NEIGHBOUR_NFEV = 5
"""Evaluations of each neighbour's refit on every window (warm-started from the winner)."""
SCAN_WINDOWS = 5
"""Windows (evenly spread) of the delay scan's short fits; the best delay and its neighbours are then
fitted on every window."""
SCAN_KEEP = 3
"""Candidate delays whose linear starts predict best (one open-loop rollout each) get a short fit;
the scan then walks on from the best while a neighbour is untried."""
_START = {"m_rod": 0.02, "hinge_friction": 1e-3, "rail_friction": 0.05, "r2": 0.1, "r1": 1e-3, "ki": 100.0}
"""Start values for fields whose base value is 0 (log space cannot start at 0)."""
_KI_STARTS = (1.0, 10.0, 100.0)
"""Multi-start of ``ki`` [1/s x the kv start]: integral corners of 1, 10 and 100 rad/s."""
_FORCE_STARTS = (0.5, 1.0)
"""Multi-start of ``force_limit`` [x the force the recording implies]."""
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
    combinations: dict[str, list[float]] = field(default_factory=dict)
    """``name -> [value, low, high]`` (95 %) of the identifiable combinations
    (:mod:`cartpole_mj.sysid.combinations`)."""
    scale: str = "relative"
    """``"m_c"`` (the base's cart mass is a measured value) or ``"relative"`` (masses relative to ``m_c``)."""
    structure: dict[str, Any] = field(default_factory=dict)
    """The chosen model structure, the criterion and every candidate's RSS, k and BIC."""
    timing: dict[str, float] = field(default_factory=dict)
    """CPU seconds per stage (this process, all threads)."""
    windows_available: int = 0
    """Windows the recordings hold (``windows`` of them were fitted: :data:`MAX_FIT_STEPS`)."""
    length: dict[str, Any] = field(default_factory=dict)
    """Where ``l`` comes from and what was fixed by convention (:func:`length_rule`)."""
    saturated_ratio: float = float("nan")
    """The noise ratio of the force limit's own fit on the windows at the limit, when the saturated
    rows were left out of the main fit (:data:`SATURATED_WINDOWS`; nan otherwise). Above
    :data:`POOR_RATIO` the verdict is poor: the model does not explain the drive at its limit."""

    @property
    def noise_ratio(self) -> float:
        """The larger of ``rms_theta / noise_theta`` and ``rms_x_c / noise_x_c`` (see :data:`POOR_RATIO`)."""
        return max(self.rms_theta / self.noise_theta, self.rms_x_c / self.noise_x_c)

    @property
    def verdict(self) -> str:
        """``"good"`` or ``"poor"`` (:attr:`noise_ratio` above :data:`POOR_RATIO`, or not finite, or a
        fitted field the recordings cannot tell: :attr:`unidentifiable`)."""
        r = self.noise_ratio
        sat_ok = math.isnan(self.saturated_ratio) or self.saturated_ratio <= POOR_RATIO
        good = math.isfinite(r) and r <= POOR_RATIO and sat_ok and not self.unidentifiable
        return "good" if good else "poor"

    def unbounded_combinations(self) -> tuple[str, ...]:
        """Combinations whose 95 % interval is unbounded (a bound not finite: the recordings do not
        determine them; null in JSON, with :data:`UNBOUNDED_REASON`)."""
        return tuple(k for k, (v, lo, hi) in self.combinations.items()
                     if not (math.isfinite(lo) and math.isfinite(hi)))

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
                "unidentifiable": list(self.unidentifiable),
                "scale": {"reference": self.scale, "m_c": self.params.m_c,
                          "note": SCALE_NOTE if self.scale == "relative" else "m_c given (measured)"},
                "combinations": {k: _combination_entry(k, v, k in self.unbounded_combinations())
                                 for k, v in self.combinations.items()},
                "structure": self.structure, "timing": self.timing, "length": self.length,
                "windows_available": self.windows_available,
                "saturated_noise_ratio": self.saturated_ratio}


UNBOUNDED_REASON = ("unbounded: the recording does not determine it (it depends on a fitted field "
                    "the recording cannot tell, or its variance is not finite)")
"""The ``note`` of a combination whose interval is unbounded (its ``ci95`` bounds are null in JSON)."""


def _combination_entry(name: str, v: list[float], unbounded: bool) -> dict[str, Any]:
    """One combination in JSON: value, 95 % interval (non-finite bounds become null), unit, and a
    ``note`` saying why when the interval is unbounded."""
    entry: dict[str, Any] = {"value": v[0], "ci95": [v[1], v[2]], "unit": _UNITS.get(name, "")}
    if unbounded:
        entry["note"] = UNBOUNDED_REASON
    return entry


SCALE_NOTE = ("relative: positions under a velocity command cannot tell one overall mass scale; m_c = "
              "1 assumed, every mass, kv, ki, damping and friction is relative to it (give the measured "
              "m_c: --mc or --base-plant-file); the combinations are absolute")


def _units() -> dict[str, str]:
    from cartpole_mj.sysid.combinations import COMBINATIONS

    return dict(COMBINATIONS)


_UNITS = _units()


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
    rows: np.ndarray | None = None  # (W, 2): recording index and row of each window's start
    mask: np.ndarray | None = None  # (W, n) bool: the rows compared (None: all; False: left out)

    def observed(self) -> np.ndarray:
        """``(W, n)`` weights of the compared rows (1) and of those left out (0)."""
        return np.ones(self.theta.shape) if self.mask is None else self.mask.astype(float)

    def cmd(self, delay: int) -> np.ndarray:
        """``(W, n)`` commands acting in each period for an actuation delay of ``delay`` periods."""
        return self.hist[:, self.lead - delay:self.lead - delay + self.n]


def _windows(recordings: list[dict[str, np.ndarray]], window: float, lead: int = 0,
             base: PlantParams | None = None, forbidden: list[np.ndarray] | None = None) -> _Windows:
    """The recordings cut into windows of ``window`` s after ``lead`` periods. ``forbidden`` (per
    recording, a boolean per row: rows the model cannot explain, e.g. a drive at its force limit):
    a window that starts on a forbidden row starts at the next allowed one instead, compares only up
    to the next forbidden row or its own end (the rest masked: :attr:`_Windows.mask`), and is dropped
    when fewer than :data:`MIN_WINDOW_SHARE` of its rows remain; the windows still tile the recording
    (no row compared twice)."""
    from cartpole_mj.sysid.replay import estimate_velocity

    parts = []
    ts_all = set()
    masked = forbidden is not None
    for ri, cols in enumerate(recordings):
        info = check_recording(cols, base)
        ts, rows = info.control_period, info.rows
        ts_all.add(ts)
        if round(window / ts) < 2:
            raise ParameterError("window", f"{window!r} s is shorter than two control periods ({ts:g} s)")
        n, count = count_windows(info, window, lead, "a recording")
        starts = lead + np.arange(count) * n
        mask = np.ones((count, n), dtype=bool)
        if masked:
            starts, mask = _allowed(starts, n, np.asarray(forbidden[ri][:rows], dtype=bool), rows)
            count = len(starts)
        w = estimate_velocity(cols["theta"][:rows], ts)
        v = estimate_velocity(cols["x_c"][:rows], ts)
        idx = np.minimum(starts[:, None] + np.arange(n)[None, :], rows - 2)
        hist = cols["v_bar"][np.minimum(starts[:, None] - lead + np.arange(lead + n)[None, :], rows - 2)]
        if base is not None and base.inner_loop == "pi":
            e0 = _pi_integral(cols, base, ts, _delay_periods(base, ts) or 0)[starts]
        else:
            e0 = np.zeros(count)
        parts.append((cols["theta"][starts], cols["x_c"][starts], w[starts], v[starts], hist,
                      cols["theta"][idx + 1], cols["x_c"][idx + 1], e0,
                      np.column_stack([np.full(count, len(parts)), starts]), mask, n))
    if len(ts_all) != 1 or len({p[-1] for p in parts}) != 1:
        raise ParameterError("RECORDING", f"recordings have different control periods {sorted(ts_all)}")
    cat = [np.concatenate([p[i] for p in parts]) for i in range(10)]
    return _Windows(ts_all.pop(), parts[0][-1], lead, *cat[:9], mask=cat[9] if masked else None)


MIN_WINDOW_SHARE = 0.2
"""A window of which fewer than this share of the rows can be compared (the rest forbidden: a drive
at its limit) is left out of the fit."""


def _allowed(starts: np.ndarray, n: int, forbidden: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Window starts moved off forbidden rows and the mask of each window's compared rows
    (:func:`_windows`)."""
    ok = ~forbidden[:rows]
    ok[rows - 1:] = False  # the last row has no command: never a start
    good, bad = np.flatnonzero(ok), np.append(np.flatnonzero(~ok), rows)
    i = np.searchsorted(good, starts)
    s = np.where(i < len(good), good[np.minimum(i, len(good) - 1)], rows)
    nxt = bad[np.searchsorted(bad, s)]  # the first forbidden row after each new start
    # compared rows s + 1 .. s + length: before the next forbidden row, within the window's own end
    length = np.minimum(nxt - 1, np.minimum(starts + n, rows - 1)) - s
    keep = length >= max(2, MIN_WINDOW_SHARE * n)
    mask = np.arange(n)[None, :] < length[keep, None]
    return s[keep].astype(int), mask


def _pi_integral(cols: dict[str, np.ndarray], params: PlantParams, ts: float, delay: int = 0) -> np.ndarray:
    """:func:`cartpole_mj.sysid.replay.pi_integral` (the PI integral the recording implies, every row),
    fast: where the anti-windup clamp never binds it is one cumulative sum (equal to the row-by-row
    recurrence to rounding: a start value of the fit, whose window start states are free), else the
    recurrence on Python floats (the same arithmetic, bit for bit). The fit rebuilds it for every PI
    start (:func:`identify`'s ``windows_for``); row by row on numpy scalars it took 2.6 us a row,
    5 s per call on a 2-million-row recording."""
    x = np.asarray(cols["x_c"], dtype=float)
    u = np.nan_to_num(np.asarray(cols["v_bar"], dtype=float))
    bound = params.force_limit / params.ki if params.ki > 0 else math.inf
    cmd = np.concatenate([np.zeros(min(delay, len(x))), u[:max(len(x) - delay, 0)]])[:len(x)]
    inc = ts * cmd[:-1] - np.diff(x)
    free = np.concatenate([[0.0], np.cumsum(inc)])
    if not len(free) or np.max(np.abs(free)) <= 0.999 * bound:
        return free
    e = [0.0] * len(x)
    xs, cs = x.tolist(), cmd.tolist()
    ek = 0.0
    for k in range(len(xs) - 1):
        ek = min(bound, max(-bound, ek + ts * cs[k] - (xs[k + 1] - xs[k])))
        e[k + 1] = ek
    return np.asarray(e)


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



def _check(recordings: list[dict[str, np.ndarray]], base: PlantParams, fit: tuple[str, ...], window: float,
           lead: int) -> tuple[_Windows, list]:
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
                   fit: tuple[str, ...] | None = None, window: float = 0.5,
                   delay_periods: tuple[int, ...] | None = None, *, max_delay: float = MAX_DELAY) -> None:
    """Raise the input error :func:`identify` would raise on these arguments, without any fit
    (the recordings' physical sense, :func:`cartpole_mj.sysid.recording.check_recording`, and their
    length against ``window`` and the delay lead)."""
    _plan(recordings, base or PlantParams(), fit, window, delay_periods, max_delay)


def _plan(recordings: list[dict[str, np.ndarray]], base: PlantParams, fit: tuple[str, ...] | None,
          window: float, delay_periods: tuple[int, ...] | None, max_delay: float
          ) -> tuple[tuple[int, ...], int, _Windows, list]:
    """Every input check of :func:`identify`: ``(delay candidates [timesteps], substeps, windows, infos)``."""
    if not recordings:
        raise ParameterError("RECORDING", "no recording")
    if not (math.isfinite(max_delay) and 0.0 <= max_delay <= 0.5):
        raise ParameterError("max_delay", f"must be in [0, 0.5] s, got {max_delay!r}")
    ts = check_recording(recordings[0], base).control_period
    if whole_multiple(ts, base.timestep) is None:
        raise ParameterError("timestep", f"the recordings' control period {ts:g} s is not a whole "
                             f"multiple of the plant's physics timestep {base.timestep!r} s")
    candidates = _delay_candidates(base, ts, fit is None and delay_periods is None, delay_periods, max_delay)
    substeps = round(ts / base.timestep)
    lead = -(-max(candidates) // substeps)
    win, infos = _check(recordings, base, fit if fit is not None else DEFAULT_FIT, window, lead)
    return candidates, substeps, win, infos




# --- the fit -----------------------------------------------------------------------------------------

_DEBUG = False
_TYPICAL = {"m_p": 0.2, "m_rod": 0.05, "l": 0.5, "r1": 0.03, "r2": 1.0, "hinge_friction": 0.005,
            "rail_friction": 0.3, "kv": 300.0, "ki": 1000.0, "force_limit": 10.0}
"""Magnitudes of the fields (the unit of the solver's scaled parameters where a start value is 0)."""
_LOWER = {"m_p": 1e-3, "kv": 1e-3, "force_limit": 1e-3, "l": 1e-2}
"""Lower bounds of the fields (PlantParams' ranges); the others are >= 0."""
_STATE_STEPS = (1e-6, 1e-6, 1e-5, 1e-5, 1e-8)
"""Finite-difference steps of the window start states: theta [rad], x_c [m], their rates, the PI
integral [m]."""
LSMR_COLUMNS = 64
"""Unknowns above which the trust-region steps use LSMR on the sparse Jacobian instead of an SVD of
the dense one (``least_squares(tr_solver="lsmr")``, tolerances 1e-10). The SVD costs ``m N^2`` for ``m``
residuals and ``N`` unknowns, both growing with the windows, so its time grows as their cube: on 24
windows of 1 s (a 2-million-row recording) it was 3.4 s per step, more than the rollouts. LSMR on the
``2 n (p + ns)`` entries per window gives the same steps (measured on that problem: cost and fields
equal to 9 digits after 5 evaluations, 8.6 against 15.0 s of CPU)."""
_PARAM_STEP = 1e-4
"""Finite-difference step of the scaled plant parameters (relative, at least 1e-4 of the field's scale)."""


class _Problem:
    """The least-squares problem of one model structure (inner loop, actuation delay in timesteps).

    Unknowns ``z``: the fitted fields divided by their scale, then per window its start state
    (theta, x_c, theta_dot, x_c_dot, and with a PI loop the integral). Residual: the whitened
    errors ``(prediction - recording) / noise floor`` of theta and x_c, every window.
    """

    def __init__(self, win: _Windows, base: PlantParams, fit: tuple[str, ...], delay_steps: int, pi: bool,
                 floors: dict[str, float], start: PlantParams, nthread: int | None, bar: Any) -> None:
        self.win, self.fit, self.d, self.pi = win, fit, delay_steps, pi
        loop = {"inner_loop": "pi", "ki": base.ki or 10.0 * base.kv} if pi else {}
        self.base = dataclasses.replace(base, actuation_delay=delay_steps * base.timestep, **loop)
        self.scale = np.array([max(abs(getattr(start, f)), 1e-3 * _TYPICAL[f]) for f in fit])
        self.lower = np.concatenate([[_LOWER.get(f, 0.0) / s for f, s in zip(fit, self.scale, strict=True)],
                                     np.full(self.ns * len(win.theta0), -np.inf)])
        self.w = np.array([1.0 / floors["theta"], 1.0 / floors["x_c"]])
        self.nthread, self.bar = nthread, bar
        from cartpole_mj.plant.mujoco_plant import substeps_for  # MuJoCo: not for `identify --help`

        self.substeps = substeps_for(win.ts, base.timestep)
        self._cache: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def ns(self) -> int:
        return 5 if self.pi else 4

    @property
    def p(self) -> int:
        return len(self.fit)

    @property
    def sparse(self) -> bool:
        """Sparse Jacobian and LSMR steps (:data:`LSMR_COLUMNS`)."""
        return self.p + self.ns * len(self.win.theta0) > LSMR_COLUMNS

    def z0(self, start: PlantParams, states: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
        win = self.win
        st = states or (win.theta0, win.x0, win.w0, win.v0, win.e0)
        plant = np.array([getattr(start, f) for f in self.fit]) / self.scale
        return np.concatenate([np.maximum(plant, self.lower[:self.p]), *st[:self.ns]])

    def plant(self, z: np.ndarray) -> PlantParams | None:
        try:
            return dataclasses.replace(self.base, **{f: float(v * s) for f, v, s in
                                                     zip(self.fit, z[:self.p], self.scale, strict=True)})
        except ParameterError:  # outside a range: a large residual steers the solver back
            return None

    def states(self, z: np.ndarray) -> list[np.ndarray]:
        nw, p = len(self.win.theta0), self.p
        return [z[p + i * nw:p + (i + 1) * nw] for i in range(self.ns)]

    def simulate(self, plants: list[PlantParams], states: list[np.ndarray], rows: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop predictions of windows ``rows`` (one per plant) from ``states``."""
        from cartpole_mj.simulation.rollout import (
            fast_open_loop_rollout,
            fast_pi_open_loop_rollout,
            fast_rollout_supported,
        )

        win = self.win
        hist = win.hist[rows]
        start = ExplicitState(states[0], states[1], states[2], states[3])
        if self.bar is not None:
            self.bar.update(len(rows) * win.n * self.substeps)
        if fast_rollout_supported(plants[0]):
            return fast_open_loop_rollout(plants, win.ts, start, hist[:, win.lead:], hist[:, :win.lead],
                                          nthread=self.nthread)
        dp, whole = divmod(self.d, self.substeps)
        if whole == 0 and dp <= win.lead:  # whole periods: the delay as a shift of the commands in flight
            plants = [dataclasses.replace(p, actuation_delay=0.0) for p in plants]
            cmd = hist[:, win.lead - dp:win.lead - dp + win.n]
            if self.pi and FAST_PI_ROLLOUT and not plants[0].measurement_delay:  # mujoco.rollout
                th, xc, _ = fast_pi_open_loop_rollout(plants, win.ts, start, cmd, states[4],
                                                      nthread=self.nthread)
                return th, xc
        else:
            cmd = hist[:, win.lead:]
        return open_loop_rollout(plants, win.ts, start, cmd, states[4] if self.pi else None)

    def _errors(self, th: np.ndarray, xc: np.ndarray, rows: np.ndarray) -> np.ndarray:
        r = np.stack([(th - self.win.theta[rows]) * self.w[0], (xc - self.win.x[rows]) * self.w[1]])
        r = np.where(np.isfinite(r), r, 1e3)  # (2, B, n)
        return r if self.win.mask is None else r * self.win.mask[rows]  # rows left out: 0

    @property
    def observations(self) -> int:
        """Residuals compared (theta and x_c of every row not left out: :attr:`_Windows.mask`)."""
        m = self.win.mask
        return 2 * (self.win.theta.size if m is None else int(m.sum()))

    def residual(self, z: np.ndarray) -> np.ndarray:
        plant = self.plant(z)
        nw = len(self.win.theta0)
        if plant is None:
            return np.full(2 * nw * self.win.n, 1e3)
        rows = np.arange(nw)
        r = self._errors(*self.simulate([plant] * nw, self.states(z), rows), rows).ravel()
        self._cache = (z.copy(), r)
        return r

    def jac(self, z: np.ndarray) -> np.ndarray:
        """Forward differences, every perturbed run in one rollout call: ``p`` perturbed plants x all
        windows, plus each window's start state perturbed in its own run."""
        nw, n, p, ns = len(self.win.theta0), self.win.n, self.p, self.ns
        if self._cache is None or not np.array_equal(self._cache[0], z):
            self.residual(z)
        r0 = self._cache[1].reshape(2, nw, n)  # type: ignore[index]
        h = _PARAM_STEP * np.maximum(np.abs(z[:p]), 1.0)
        plants, rows = [], np.tile(np.arange(nw), p + ns)
        states = [np.tile(s, p + ns) for s in self.states(z)]
        base_plant = self.plant(z)
        for i in range(p):
            zi = z.copy()
            zi[i] += h[i]
            plants += [self.plant(zi) or base_plant] * nw
        plants += [base_plant] * (ns * nw)
        for k in range(ns):
            states[k][(p + k) * nw:(p + k + 1) * nw] += _STATE_STEPS[k]
        th, xc = self.simulate(plants, states, rows)  # type: ignore[arg-type]
        d = (self._errors(th, xc, rows) - np.tile(r0, (1, p + ns, 1))).reshape(2, p + ns, nw, n)
        if self.sparse:
            return self._sparse_jac(d, h)
        J = np.zeros((2, nw, n, p + ns * nw))
        for i in range(p):
            J[:, :, :, i] = d[:, i] / h[i]
        for k in range(ns):
            cols = p + k * nw + np.arange(nw)
            J[:, np.arange(nw), :, cols] = np.moveaxis(d[:, p + k], 1, 0) / _STATE_STEPS[k]
        return J.reshape(2 * nw * n, -1)

    def _sparse_jac(self, d: np.ndarray, h: np.ndarray) -> Any:
        """The Jacobian as a sparse matrix: the plant columns dense, each window's start-state columns
        only on that window's rows (``2 n (p + ns)`` entries per window instead of ``2 n (p + ns nw)``)."""
        from scipy.sparse import csr_matrix

        nw, n, p, ns = len(self.win.theta0), self.win.n, self.p, self.ns
        m = 2 * nw * n
        plant = np.moveaxis(d[:, :p], 1, -1).reshape(m, p) / h  # rows (channel, window, step)
        state = np.moveaxis(d[:, p:], 1, -1).reshape(m, ns) / np.asarray(_STATE_STEPS[:ns])
        window = np.tile(np.repeat(np.arange(nw), n), 2)
        cols = np.concatenate([np.broadcast_to(np.arange(p), (m, p)),
                               p + np.arange(ns)[None, :] * nw + window[:, None]], axis=1)
        data = np.concatenate([plant, state], axis=1)
        indptr = np.arange(m + 1) * (p + ns)
        return csr_matrix((data.ravel(), cols.ravel(), indptr), shape=(m, p + ns * nw))

    def solve(self, z0: np.ndarray, max_nfev: int, behind: tuple[float, float] | None = None) -> Any:
        """``least_squares`` from ``z0``; ``behind = (reference cost, margin)``: stop early once this
        fit is decided to end above the reference (:func:`_decided_behind`)."""
        from scipy.optimize import least_squares

        upper = np.full(z0.shape, np.inf)
        lsmr = {"tr_solver": "lsmr", "tr_options": {"atol": 1e-10, "btol": 1e-10}} if self.sparse else {}
        fun, callback = self.residual, None
        if behind is not None:
            costs: list[float] = []

            def fun(z: np.ndarray) -> np.ndarray:
                r = self.residual(z)
                if not costs:  # the start's cost: the first iteration's drop
                    costs.append(0.5 * float(r @ r))
                return r

            def callback(intermediate_result: Any) -> None:  # the name scipy passes the result by
                res = intermediate_result
                costs.append(float(res.cost))
                if _decided_behind(costs, max_nfev - int(res.nfev), *behind):
                    raise StopIteration

        return least_squares(fun, z0, jac=self.jac, bounds=(self.lower, upper), method="trf",
                             x_scale="jac", max_nfev=max_nfev, ftol=FTOL, xtol=FTOL, callback=callback,
                             **lsmr)


def _decided_behind(costs: list[float], left: int, reference: float, margin: float) -> bool:
    """Whether a fit whose cost went ``costs`` (the start's, then after each iteration) is decided to
    end above ``reference + margin`` within its ``left`` evaluations: its excess is more than
    ``left`` times its largest drop so far (its fastest rate: not the last drop, which is 0 after a
    rejected step and can be followed by a large one), so spending them would not change which fit
    is better (the delay scan, the force limit's starts, the neighbours of the best delay;
    :data:`STOP_EARLY`). A rule of thumb, not a bound: a fit can speed up (the stopped fit's cost,
    reported, is then above the one it would have reached)."""
    if not STOP_EARLY or len(costs) < 2:
        return False
    drop = max(max(a - b for a, b in pairwise(costs)), 0.0)
    return costs[-1] - reference > margin + max(left, 0) * drop


@dataclass
class _Fit:
    problem: _Problem
    sol: Any
    residual: np.ndarray
    rss: float
    k: int

    @property
    def params(self) -> PlantParams:
        return self.problem.plant(self.sol.x)  # type: ignore[return-value]

    def bic(self) -> float:
        """Schwarz's criterion ``N ln(RSS / N) + k ln N`` of the whitened residual."""
        n = self.problem.observations
        return n * math.log(max(self.rss, 1e-300) / n) + self.k * math.log(n)


def _fit(problem: _Problem, start: PlantParams, max_nfev: int, z0: np.ndarray | None = None,
              extra_k: int = 0, behind: tuple[float, float] | None = None) -> _Fit:
    sol = problem.solve(problem.z0(start) if z0 is None else z0, max_nfev, behind)
    r = np.asarray(sol.fun)  # the residual at sol.x (no rollout again)
    if _DEBUG:
        print(f"fit {'PI' if problem.pi else 'P'} d={problem.d} w={len(problem.win.theta0)} nfev={sol.nfev} "
              f"njev={sol.njev} cost={sol.cost:.6g} status={sol.status}", file=sys.stderr)
    return _Fit(problem, sol, r, float(r @ r), len(sol.x) + extra_k)


def _select_windows(win: _Windows, max_steps: int, substeps: int) -> _Windows:
    """At most ``max_steps`` physics steps of windows, spread evenly over the recording(s)."""
    nw = len(win.theta0)
    keep = max(1, max_steps // (win.n * substeps))
    if nw <= keep:
        return win
    idx = np.unique(np.linspace(0, nw - 1, keep).round().astype(int))
    return _Windows(win.ts, win.n, win.lead, win.theta0[idx], win.x0[idx], win.w0[idx], win.v0[idx],
                    win.hist[idx], win.theta[idx], win.x[idx], win.e0[idx],
                    None if win.rows is None else win.rows[idx], None if win.mask is None else win.mask[idx])


def _delay_candidates(base: PlantParams, ts: float, scan: bool, delay_periods: tuple[int, ...] | None,
                      max_delay: float) -> tuple[int, ...]:
    """Candidate actuation delays [physics timesteps] (one: the base's, when not scanned)."""
    s = round(ts / base.timestep)
    if delay_periods:
        return tuple(sorted({int(d) * s for d in delay_periods}))
    if scan:
        return tuple(range(round(max_delay / base.timestep) + 1))
    return (round(base.actuation_delay / base.timestep),)


def _combination_intervals(params: PlantParams, fit: tuple[str, ...], cov: np.ndarray,
                           delay_ci: tuple[float, float] | None,
                           unidentifiable: tuple[str, ...] = ()) -> dict[str, list[float]]:
    """``[value, low, high]`` (95 %) of every identifiable combination: the delta method on the fitted
    fields' covariance (a forward-difference gradient of :func:`combinations`); the delay's interval
    from its scan (``delay_ci``)."""
    from cartpole_mj.sysid.combinations import combinations

    c0 = combinations(params)
    names = list(c0)
    G = np.zeros((len(names), len(fit)))
    for i, f in enumerate(fit):
        v = getattr(params, f)
        h = 1e-6 * max(abs(v), 1e-3 * _TYPICAL[f])
        try:
            ci = combinations(dataclasses.replace(params, **{f: v + h}))
        except ParameterError:
            ci = c0
        G[:, i] = [(ci[k] - c0[k]) / h for k in names]
    var = np.einsum("ij,jk,ik->i", G, cov, G) if len(fit) else np.zeros(len(names))
    blind = [i for i, f in enumerate(fit) if f in unidentifiable]
    if blind:  # a combination that depends on a field the data cannot tell is unbounded
        var = np.where(np.any(G[:, blind] != 0.0, axis=1), np.inf, var)
    out = {}
    for j, k in enumerate(names):
        s = math.sqrt(var[j]) if math.isfinite(var[j]) and var[j] >= 0 else math.inf
        out[k] = [c0[k], c0[k] - 1.96 * s, c0[k] + 1.96 * s]
    if delay_ci is not None:
        out["actuation_delay"] = [c0["actuation_delay"], *delay_ci]
    return out


def identify(recordings: list[dict[str, np.ndarray]], base: PlantParams | None = None,
             fit: tuple[str, ...] | None = None, window: float = 0.5,
             delay_periods: tuple[int, ...] | None = None, max_nfev: int = 100, *,
             m_c_known: bool = False, max_delay: float = MAX_DELAY, inner_loop: str = "auto",
             max_fit_steps: int = MAX_FIT_STEPS, progress: bool = False,
             nthread: int | None = None, length_known: bool | None = None) -> Identification:
    """Fit the plant to the recordings (positions and ``v_bar`` only); module docstring.

    Parameters
    ----------
    recordings : column dicts (:func:`cartpole_mj.sysid.replay.load_recording`), same control period.
    base : the plant whose other fields stay (default :class:`PlantParams` ``()``); its ``m_c`` is the
        scale (``m_c_known``) and its ``l`` the pivot-to-tip length.
    fit : fields to fit (:data:`FITTABLE`); default (None, or :data:`DEFAULT_FIT` given): DEFAULT_FIT,
        ``ki`` with a PI loop, and the actuation delay scanned over ``0 .. max_delay``.
    window : fitting window [s] (short: open-loop predictions of a swinging pendulum diverge).
    delay_periods : candidate actuation delays in control periods; ``()``: keep the base's; None:
        scan ``0 .. max_delay`` in physics timesteps when ``fit`` is the default, else keep the base's.
    max_nfev : bound on residual evaluations of the final fit (the delay scan's short fits get
        ``max(6, max_nfev // 8)`` each).
    m_c_known : the base's ``m_c`` is a measured value (else the masses are relative to ``m_c = 1``;
        the output says ``scale: relative``).
    max_delay : the longest actuation delay scanned [s].
    inner_loop : ``"auto"`` (the base's loop; a P base gets a PI fit too when the P fit leaves more
        than :data:`PI_TRY_RATIO` x the noise and ``fit`` is the default, chosen by BIC), ``"p"`` or ``"pi"``.
    max_fit_steps : physics steps of windows per residual evaluation (longer recordings: evenly
        spread windows), the bound on the time of any recording.
    progress : a progress bar on stderr (tqdm).
    nthread : threads of the rollouts (default: the cores this process may use).
    length_known : the base's ``l`` is the measured pivot-to-tip length (default: when ``base`` is
        given). Else, with the default ``fit``, :func:`length_rule` decides: ``l`` stays the base's
        while the recorded ``l_eq`` is within its reach (a tip mass plus a rod of that length),
        otherwise ``l`` is fitted in place of ``m_rod`` (held at the base's: the default plant's 0,
        an equivalent point mass). The output's ``length`` says which, and what was fixed by convention.
    """
    from cartpole_mj.sysid.blas_threads import single_blas_thread

    with single_blas_thread(SINGLE_BLAS_THREAD):
        return _identify(recordings, base, fit, window, delay_periods, max_nfev, m_c_known=m_c_known,
                         max_delay=max_delay, inner_loop=inner_loop, max_fit_steps=max_fit_steps,
                         progress=progress, nthread=nthread, length_known=length_known)


def _identify(recordings: list[dict[str, np.ndarray]], base: PlantParams | None,
              fit: tuple[str, ...] | None, window: float, delay_periods: tuple[int, ...] | None,
              max_nfev: int, *, m_c_known: bool, max_delay: float, inner_loop: str, max_fit_steps: int,
              progress: bool, nthread: int | None, length_known: bool | None) -> Identification:
    """:func:`identify`, its BLAS on one thread."""
    import time

    from tqdm import tqdm

    from cartpole_mj.sysid.linear import linear_fit

    timing: dict[str, float] = {}
    clock = time.process_time()

    def lap(stage: str) -> None:
        nonlocal clock
        now = time.process_time()
        timing[stage] = timing.get(stage, 0.0) + now - clock
        clock = now

    if length_known is None:
        length_known = base is not None
    base = base or PlantParams()
    auto = fit is None or tuple(fit) in (DEFAULT_FIT, (*DEFAULT_FIT, "ki"))  # the default, given or not
    fit = None if auto else fit
    if inner_loop not in ("auto", "p", "pi"):
        raise ParameterError("inner_loop", f"must be auto, p or pi, got {inner_loop!r}")
    pi = inner_loop == "pi" or (inner_loop == "auto" and base.inner_loop == "pi")
    if auto:
        fit = DEFAULT_FIT + (("ki",) if pi else ())
    assert fit is not None
    pi = pi or "ki" in fit
    if pi and base.ki == 0.0:
        base = dataclasses.replace(base, inner_loop="pi", ki=10.0 * base.kv)
    if progress:  # the stages before the bar's (checks, linear start: linear in the rows, bounded)
        rows_in = sum(len(r["t"]) for r in recordings)
        print(f"identify: checking {rows_in} rows", file=sys.stderr, flush=True)
    candidates, substeps, win, infos = _plan(recordings, base, None if auto else fit, window, delay_periods,
                                             max_delay)
    ts = win.ts
    nw_all = len(win.theta0)
    grid = win  # every window, none left out (the force limit's windows come from it)
    win = _select_windows(win, max_fit_steps, substeps)
    floors = {c: float(np.sqrt(np.mean([noise_floor(rec[c][:i.rows], c)["floor"] ** 2
                                         for rec, i in zip(recordings, infos, strict=True)])))
              for c in ("theta", "x_c")}
    lap("checks")
    try_pi = inner_loop != "p" and (auto or pi)
    if progress:
        from cartpole_mj.sysid.linear import MAX_ROWS

        used = sum(min(i.rows, MAX_ROWS) for i in infos)
        print(f"identify: linear start on {used} rows, {len(candidates)} candidate delays; then "
              f"{min(len(win.theta0), nw_all)} of {nw_all} windows fitted", file=sys.stderr, flush=True)
    lin = linear_fit(recordings, base, ts, candidates, length="auto" if auto and not length_known else "base",
                     pi=try_pi)
    if lin.length_fitted:  # l_eq outside the assumed l's reach: fit l, hold m_rod (length_rule)
        fit = tuple("l" if f == "m_rod" else f for f in fit)
    length = length_rule(base, bool(length_known), lin.length_fitted, lin.l_eq if auto else math.nan)
    lap("linear start")
    fit_force = try_pi and lin.saturation >= SATURATION_MIN and (auto or "force_limit" in fit)
    left_out: dict[str, Any] | None = None
    pi_evident = bool(lin.pi_cost and lin.delay_cost) and (
        min(lin.pi_cost.values()) < PI_LINEAR_RATIO * min(lin.delay_cost.values()))
    if fit_force and auto and SATURATED_WINDOWS and lin.saturated_rows and (pi or pi_evident):
        # (only for a drive the linear start takes for PI: a P drive keeps every row)
        # the rows at the limit (and SATURATION_PAD around them) left out of the fit; the limit is
        # fitted alone on the windows that hold them once the rest is identified (_force_alone)
        forbidden = [_pad(f, round(SATURATION_PAD / ts)) for f in lin.saturated_rows]
        clean = _windows(recordings, window, win.lead, base, forbidden)
        left_out = {"rows": int(sum(f[:i.rows].sum() for f, i in zip(forbidden, infos, strict=True))),
                    "of_rows": int(sum(i.rows for i in infos)), "pad": SATURATION_PAD,
                    "windows_kept": len(clean.theta0), "windows_grid": nw_all}
        if len(clean.theta0) >= MIN_CLEAN_WINDOWS:
            nw_all = len(clean.theta0)
            win = _select_windows(clean, max_fit_steps, substeps)
            fit_force = False
            left_out["forbidden"] = forbidden
        else:
            left_out["fallback"] = (f"only {len(clean.theta0)} windows clear of the limit (fewer than "
                                    f"{MIN_CLEAN_WINDOWS}): the limit fitted jointly on every window")
    core = tuple(f for f in fit if f not in ("ki", "force_limit"))
    pi_fields = (*core, "ki", *(("force_limit",) if fit_force else ())) if auto else fit
    p_fields = core if auto else tuple(f for f in fit if f != "ki")
    pi_base = base if base.inner_loop == "pi" else dataclasses.replace(base, inner_loop="pi",
                                                                        ki=10.0 * base.kv)

    def fields_of(is_pi: bool) -> tuple[str, ...]:
        return pi_fields if is_pi else p_fields

    def windows_for(start: PlantParams, is_pi: bool, w: _Windows) -> _Windows:
        """``w`` with the PI integral at each window start rebuilt with ``start`` (its ki, force
        limit and delay), or ``w`` itself for a P loop."""
        if not is_pi or w.rows is None:
            return w
        dp = round(start.actuation_delay / ts)
        e = [_pi_integral(rec, start, ts, dp) for rec in recordings]
        return dataclasses.replace(w, e0=np.array([e[int(r)][int(k)] for r, k in w.rows]))

    chosen: dict[tuple[int, bool], tuple[PlantParams, float]] = {}

    def lin_start(d: int, is_pi: bool) -> PlantParams | None:
        """The linear start of delay ``d`` for the loop (None: no physical one)."""
        if not is_pi:
            s = lin.starts.get(d)
            return None if s is None else dataclasses.replace(base, **{f: getattr(s, f) for f in p_fields})
        s = lin.pi_starts.get(d)
        if s is None:
            return None
        keep = pi_fields if auto else tuple(f for f in pi_fields if f not in ("ki", "force_limit"))
        return dataclasses.replace(pi_base, actuation_delay=d * base.timestep,
                                   **{f: getattr(s, f) for f in keep})

    def start_for(d: int, is_pi: bool = pi) -> PlantParams:
        """The linear start of delay ``d``, or the base where that predicts better (one rollout each);
        its cost on the scan windows is kept in ``chosen`` (the delay scan ranks by it)."""
        if (d, is_pi) not in chosen:
            own = lin_start(d, is_pi)
            fallback = pi_base if is_pi else base
            options = [s for s in (own, fallback) if s is not None]
            costs = []
            for s in options:
                pr = _Problem(windows_for(s, is_pi, scan_win), fallback, fields_of(is_pi), d, is_pi,
                              floors, s, nthread, None)
                costs.append(float(np.sum(pr.residual(pr.z0(s)) ** 2)))
            i = int(np.argmin(costs))
            chosen[(d, is_pi)] = (options[i], costs[i])
        return chosen[(d, is_pi)][0]

    nw, n = len(win.theta0), win.n
    scan_win = _select_windows(win, SCAN_WINDOWS * n * substeps, substeps)
    per_iter = nw * n * substeps * (1 + len(fit) + 5)
    short = max(6, max_nfev // 10)
    total = per_iter * (short * min(len(candidates), SCAN_KEEP + 2) + max_nfev // 3)
    bar = tqdm(total=total, desc="identify", unit="step", unit_scale=True, file=sys.stderr,
               disable=not progress, leave=False)
    scanned = len(candidates) > 1
    structures: list[dict[str, Any]] = []

    def problem(d: int, is_pi: bool, start: PlantParams, w: _Windows = win) -> _Problem:
        return _Problem(windows_for(start, is_pi, w), pi_base if is_pi else base, fields_of(is_pi), d, is_pi,
                        floors, start, nthread, bar)

    def scan(is_pi: bool) -> tuple[int, PlantParams, dict[int, _Fit]]:
        """One loop structure's delay scan on its own linear starts: short fits on the scan windows
        (walking on while a neighbour of the best is untried; a fit decided to end above the best so
        far stops early). Returns the best delay, its start for the fit on every window and the
        scan's short fits (empty without a scan)."""
        label = "PI" if is_pi else "P"
        tried: dict[int, _Fit] = {}
        if not scanned:
            return candidates[0], start_for(candidates[0], is_pi), tried
        bar.set_description(f"identify: delay scan ({label})")
        ranked = sorted((chosen[(d, is_pi)][1], d) for d in candidates
                        if lin_start(d, is_pi) is not None and start_for(d, is_pi) is not None)
        todo = [d for _, d in ranked[:SCAN_KEEP]] or [lin.delay_steps]
        while todo:
            d = todo.pop(0)
            if d in tried:
                continue
            s = start_for(d, is_pi)
            ref = min((f.sol.cost for f in tried.values()), default=None)
            tried[d] = _fit(problem(d, is_pi, s, scan_win), s, short, extra_k=1,
                            behind=None if ref is None else (ref, 0.0))
            best_d = min(tried, key=lambda k: tried[k].rss)
            if not todo:  # walk on from the best while a neighbour is untried
                todo = [e for e in (best_d - 1, best_d + 1) if e in candidates and e not in tried]
        lap(f"delay scan ({label})")
        d_best = min(tried, key=lambda k: tried[k].rss)
        return d_best, tried[d_best].params, tried

    def refine(is_pi: bool, d_best: int, first: PlantParams, scan_fits: dict[int, _Fit]
               ) -> tuple[_Fit, dict[int, _Fit]]:
        """The scan's best delay fitted on every window, its neighbours refitted there (a neighbour
        that ends lower wins and is refined; one decided to end above the best and outside the
        delay's interval stops early). Returns the best fit and the fits on every window by delay."""
        label = "PI" if is_pi else "P"
        bar.set_description(f"identify: fit ({label})")
        if "force_limit" in fields_of(is_pi):
            # a limit below the truth binds where the drive did not and stalls at a kink: short fits
            # on every window from FORCE_UP x the scan's limit and from that limit (the start that
            # runs low second: it stops once decided behind), the better one goes on
            up = dataclasses.replace(first, force_limit=FORCE_UP * first.force_limit)
            one = _fit(problem(d_best, is_pi, up), up, FORCE_NFEV, extra_k=int(scanned))
            two = _fit(problem(d_best, is_pi, first), first, FORCE_NFEV, extra_k=int(scanned),
                       behind=(one.sol.cost, 0.0))
            run = min((two, one), key=lambda f: f.rss)
            final = _fit(run.problem, run.params, max_nfev, run.sol.x, extra_k=int(scanned))
        else:
            final = _fit(problem(d_best, is_pi, first), first, max_nfev, extra_k=int(scanned))
        lap(f"fit ({label})")
        tried = {d_best: final}
        if scanned:
            # the neighbours on every window, warm-started from the winner (a delay one step off
            # with compensating masses and kv fits almost as well: decide on all the data)
            bar.set_description(f"identify: neighbours ({label})")
            s2 = max(final.rss / max(1, final.problem.observations - len(final.sol.x)), 1.0)
            for e in (d_best - 1, d_best + 1):
                if e in candidates:
                    s = dataclasses.replace(final.params, actuation_delay=e * base.timestep)
                    pe = problem(e, is_pi, s)
                    st = (*final.problem.states(final.sol.x), pe.win.e0)
                    # outside the delay's profile interval (3.84 s^2 in RSS) and behind: decided
                    tried[e] = _fit(pe, final.params, NEIGHBOUR_NFEV, pe.z0(final.params, tuple(st)),
                                    extra_k=1, behind=(final.sol.cost, 0.5 * 3.84 * s2))
            d_new = min(tried, key=lambda k: tried[k].rss)
            if d_new != d_best:
                d_best = d_new
                tried[d_best] = _fit(tried[d_best].problem, tried[d_best].params, max_nfev,
                                     tried[d_best].sol.x, extra_k=1)
            lap(f"neighbours ({label})")
        return tried[d_best], tried

    def record(is_pi: bool, *fits: dict[int, _Fit]) -> None:
        for fs in fits:
            structures.extend({"inner_loop": "pi" if is_pi else "p", "actuation_delay": d * base.timestep,
                               "windows": len(f.problem.win.theta0), "rss": f.rss, "k": f.k, "bic": f.bic(),
                               **({"stopped_early": True} if f.sol.status == -2 else {})}
                              for d, f in sorted(fs.items()))

    try:
        lin_p = min(lin.delay_cost.values()) if lin.delay_cost else math.inf
        lin_pi = min(lin.pi_cost.values()) if lin.pi_cost else math.inf
        evident = try_pi and lin_pi < PI_LINEAR_RATIO * lin_p
        other_loop: dict[str, Any] | None = None
        if auto or scanned:
            if pi or inner_loop == "pi":
                order = [True]
            elif inner_loop == "p" or not try_pi:
                order = [False]
            else:  # a P base: the structure the linear start prefers first, the other if that is poor
                order = [True, False] if evident else [False, True]
            d0, first0, scan0 = scan(order[0])
            best, tried = refine(order[0], d0, first0, scan0)
            record(order[0], scan0, tried)
            if len(order) > 1 and _noise_ratio(best, floors) > PI_TRY_RATIO:
                # the other structure: its own delay scan on the same scan windows; fitted on every
                # window only when the scan leaves it within STRUCTURE_SCAN_RATIO of the first's
                d1, first1, scan1 = scan(order[1])
                rss0 = min((f.rss for f in scan0.values()), default=math.nan)
                rss1 = min((f.rss for f in scan1.values()), default=math.nan)
                decided = rss1 > STRUCTURE_SCAN_RATIO * rss0  # False without a scan (nan)
                other_loop = {"loop": "pi" if order[1] else "p", "scan_rss": rss1, "first_scan_rss": rss0,
                              "ratio": STRUCTURE_SCAN_RATIO, "fitted_on_every_window": not decided}
                if decided:
                    record(order[1], scan1)
                else:
                    alt, alt_tried = refine(order[1], d1, first1, scan1)
                    record(order[1], scan1, alt_tried)
                    if alt.bic() < best.bic():
                        best, tried = alt, alt_tried
            pi = best.problem.pi
        else:
            d_best = candidates[0]
            bar.set_description("identify: fit")
            first = start_for(d_best)
            pr = problem(d_best, pi, first)
            # a force limit starts at the force the recording implies; ki and force_limit get a
            # multi-start (a quarter of the evaluations each, the best goes on)
            sv = _start_values(win, base, fit)
            extra = {f: sv[f] for f in ("force_limit",) if f in fit}
            multi = _multi_starts(sv, fit)
            tried = {}
            if len(multi) > 1:
                runs = [_fit(problem(d_best, pi, first), dataclasses.replace(first, **{**extra, **m}),
                             max(6, max_nfev // 4)) for m in multi]
                run0 = min(runs, key=lambda f: f.rss)
                tried[d_best] = _fit(run0.problem, run0.params, max_nfev, run0.sol.x)
            else:
                tried[d_best] = _fit(pr, dataclasses.replace(first, **extra), max_nfev)
            best = tried[d_best]
            lap("fit")
            structures.append({"inner_loop": "pi" if pi else "p", "actuation_delay": d_best * base.timestep,
                               "windows": nw, "rss": best.rss, "k": best.k, "bic": best.bic()})
    finally:
        bar.close()
    alone = None
    if left_out is not None and "forbidden" in left_out and best.problem.pi:
        alone = _force_alone(best, grid, left_out["forbidden"], recordings, floors, max_fit_steps, substeps,
                             nthread, windows_for)
        lap("force limit alone")
    loop_note = {"linear_rss": {"p": lin_p, "pi": lin_pi if try_pi else None},
                 "pi_linear_ratio": PI_LINEAR_RATIO, "pi_try_ratio": PI_TRY_RATIO,
                 "force_limit": _force_note(best, fit_force, lin.saturation, try_pi, left_out, alone),
                 "other_loop": other_loop, "structure_scan_ratio": STRUCTURE_SCAN_RATIO}
    res = _result(best, win, floors, tried, scanned, structures, timing, nw_all, m_c_known, base, clock, lap,
                  loop_note)
    if alone is not None:  # the limit fitted alone: its value and interval join the estimates
        v, lo, hi, rel = alone["value"], alone["ci95"][0], alone["ci95"][1], alone["rel_sigma"]
        res = dataclasses.replace(res, params=dataclasses.replace(res.params, force_limit=v),
                                  estimates={**res.estimates, "force_limit": v},
                                  ci_low={**res.ci_low, "force_limit": lo},
                                  ci_high={**res.ci_high, "force_limit": hi},
                                  rel_sigma={**res.rel_sigma, "force_limit": rel},
                                  saturated_ratio=alone["noise_ratio"])
    return dataclasses.replace(res, length={**length, "l": res.params.l})


def length_rule(base: PlantParams, known: bool, fitted: bool, l_eq: float) -> dict[str, Any]:
    """Where the pendulum length ``l`` comes from, for the output (``length``: ``l``, ``source``,
    ``fixed_by_convention``, ``note``).

    A positions-only recording sees the pendulum through ``l_eq = I / (m h)`` and ``m h / M`` only
    (EQUATIONS.md section 2: both equations of motion divided by ``I`` and ``M``); the tip mass plus
    uniform rod of :class:`PlantParams` has three numbers (``m_p, m_rod, l``) for these two, so one is a
    convention unless measured. The rule: a measured ``l`` (``known``) is kept and the rod's share
    follows from ``l_eq / l``; an assumed ``l`` is kept while ``l_eq`` is within its reach
    (:func:`cartpole_mj.sysid.linear.length_in_reach`); otherwise (``fitted``) ``l`` is fitted with the
    base's ``m_rod`` held (0 for the default plant: the equivalent point mass, ``l = l_eq``). The motion,
    and every identifiable combination but ``mass_ratio``, are the same for each choice; ``mass_ratio``
    holds under the convention (a bare rod of the same motion has up to 1/3 more mass than the
    equivalent point mass): ``static_moment_per_mass`` is its identifiable counterpart."""
    eq = f"{l_eq:.4g} m" if math.isfinite(l_eq) else "not estimated"
    if known:
        return {"l": base.l, "source": "base plant (measured)", "fixed_by_convention": [],
                "note": "l is not identified: the fit adjusts m_p and m_rod to the recorded l_eq"}
    if not fitted and not math.isfinite(l_eq):
        return {"l": base.l, "source": "assumed (the base's l; no base plant file)",
                "fixed_by_convention": ["l"],
                "note": "an explicit fit set keeps the base's l (the default fit applies the length rule); "
                "give the measured l and m_c in --base-plant-file"}
    if not fitted:
        return {"l": base.l, "source": "assumed (the default plant's l; no base plant file)",
                "fixed_by_convention": ["l"],
                "note": f"the recording tells l_eq and m h / M only; its l_eq ({eq}, linear start) is within "
                f"the reach of the assumed l ({base.l:g} m: l_eq from {2 * base.l / 3:.3g} to {base.l:g} m, "
                "rod to point mass), so l is kept and the rod's share follows from l_eq / l; mass_ratio "
                "holds for this l (give the measured l and m_c in --base-plant-file)"}
    rod = ("m_rod held at 0: the equivalent point mass, l = l_eq" if base.m_rod == 0.0 else
           f"m_rod held at the base's {base.m_rod:g} kg")
    return {"l": base.l, "source": f"fitted ({rod})", "fixed_by_convention": ["m_rod"],
            "note": f"the recorded l_eq ({eq}, linear start) is outside the reach of the default l "
            f"({2 * base.l / 3:.3g} to {base.l:g} m), so l is fitted in place of m_rod ({rod}); the "
            "recording tells l_eq and m h / M only, so mass_ratio holds for this convention (a rod of "
            "the same motion has up to 1/3 more mass); give the measured l and m_c in --base-plant-file"}


def _force_note(best: _Fit, fitted: bool, saturation: float, looked: bool,
                left_out: dict[str, Any] | None = None, alone: dict[str, Any] | None = None
                ) -> dict[str, Any]:
    """Whether the force limit was identified, and why (JSON ``structure.force_limit``; with
    ``left_out``: the saturated rows left out of the fit, ``alone``: the limit's own fit on them)."""
    value = best.params.force_limit
    if left_out is not None:
        info = {k: v for k, v in left_out.items() if k != "forbidden"}
        share = info["rows"] / max(1, info["of_rows"])
        if alone is not None:
            return {"identified": True, "value": alone["value"], "saturation": saturation,
                    "left_out": {**info, "share": share}, "fitted_alone": alone,
                    "note": f"the drive saturates in {100 * saturation:.2g} % of the rows: those rows (and "
                    f"{SATURATION_PAD * 1e3:g} ms around them, {100 * share:.2g} % of the rows) were left "
                    f"out of the fit ({info['windows_kept']} windows kept, moved off or cut before them), "
                    f"and the limit was fitted alone on the {alone['windows']} windows that hold them, every "
                    f"other field held: {alone['value']:.4g} N (residual there {alone['noise_ratio']:.3g} x "
                    "the noise floor)"}
        if "fallback" in info:
            note = _force_note(best, fitted, saturation, looked)
            return {**note, "left_out": {**info, "share": share},
                    "note": f"{note['note']}; {info['fallback']}"}
        if best.problem.pi:  # no fitting window holds a saturated row
            return {"identified": False, "value": value, "saturation": saturation,
                    "left_out": {**info, "share": share},
                    "note": f"not identified: the drive saturates in {100 * saturation:.2g} % of the rows, "
                    f"none of them in a fitting window; the base plant's {value:g} N kept (give the drive's "
                    "limit in the base plant)"}
        return {"identified": False, "value": value, "saturation": saturation,
                "left_out": {**info, "share": share},
                "note": "P loop chosen: the force limit is the base plant's (not identified); the rows "
                f"where the linear start saw a PI drive at its limit ({100 * share:.2g} % with the pad) "
                "were left out of the fit"}
    if "force_limit" in best.problem.fit:
        return {"identified": True, "value": value, "saturation": saturation,
                "note": f"the drive saturates in {100 * saturation:.2g} % of the rows: fitted"}
    if not best.problem.pi:
        return {"identified": False, "value": value, "saturation": saturation,
                "note": "P loop: the force limit is the base plant's (not identified)"}
    why = (f"the drive saturates in {100 * saturation:.2g} % of the rows (below {100 * SATURATION_MIN:g} %)"
           if looked else "not looked for")
    return {"identified": False, "value": value, "saturation": saturation,
            "note": f"not identified: {why}; the base plant's {value:g} N kept (a limit the recording "
            "never reaches has no effect on it; excite harder, or give the drive's limit in the base plant)"}


def _pad(flags: np.ndarray, rows: int) -> np.ndarray:
    """``flags`` widened by ``rows`` rows on each side."""
    f = np.asarray(flags, dtype=bool)
    if rows <= 0 or not f.any():
        return f.copy()
    return np.convolve(f.astype(np.int8), np.ones(2 * rows + 1, dtype=np.int8), mode="same") > 0


def _take(win: _Windows, idx: np.ndarray) -> _Windows:
    """The windows ``idx`` of ``win``."""
    return _Windows(win.ts, win.n, win.lead, win.theta0[idx], win.x0[idx], win.w0[idx], win.v0[idx],
                    win.hist[idx], win.theta[idx], win.x[idx], win.e0[idx],
                    None if win.rows is None else win.rows[idx], None if win.mask is None else win.mask[idx])


def _force_alone(best: _Fit, grid: _Windows, forbidden: list[np.ndarray],
                 recordings: list[dict[str, np.ndarray]],
                 floors: dict[str, float], max_steps: int, substeps: int, nthread: int | None,
                 windows_for: Any) -> dict[str, Any] | None:
    """The force limit fitted alone (every other field and the delay held at ``best``'s, identified
    on the rows below the limit) on the windows of ``grid`` that hold saturated rows, from the peak
    force the recorded motion implies with ``best``'s plant
    (:func:`cartpole_mj.sysid.saturation.implied_peak`: at the limit, the motion is the limit's).
    Returns its value, 95 % interval, sigma / value, residual against the noise floor and windows."""
    from cartpole_mj.sysid.saturation import implied_peak

    n = grid.n
    assert grid.rows is not None
    hit = np.array([forbidden[int(r)][int(k) + 1:int(k) + n + 1].any() for r, k in grid.rows], dtype=bool)
    if not hit.any():
        return None
    sat = _select_windows(_take(grid, np.flatnonzero(hit)), max_steps, substeps)
    params = best.params
    peak = max(implied_peak(rec, params) for rec in recordings)
    start = dataclasses.replace(params, force_limit=float(min(max(peak, 1e-2), params.force_limit)))
    pr = _Problem(windows_for(start, True, sat), params, ("force_limit",), best.problem.d, True, floors,
                  start, nthread, None)
    f = _fit(pr, start, FORCE_ALONE_NFEV)
    J = f.sol.jac if f.sol.jac is not None else pr.jac(f.sol.x)
    J = J.toarray() if hasattr(J, "toarray") else np.asarray(J)
    s2 = max(f.rss / max(1, pr.observations - J.shape[1]), 1.0)
    cov, blind = _covariance(J, s2, 1, ("force_limit",))
    value = f.params.force_limit
    sigma = math.inf if blind else float(math.sqrt(max(cov[0, 0], 0.0)) * pr.scale[0])
    return {"value": value, "ci95": [max(value - 1.96 * sigma, 0.0), value + 1.96 * sigma],
            "rel_sigma": sigma / value if value > 0 else math.inf, "start": start.force_limit,
            "noise_ratio": _noise_ratio(f, floors), "windows": len(sat.theta0),
            "evaluations": int(f.sol.nfev)}


def _noise_ratio(f: _Fit, floors: dict[str, float]) -> float:
    r = f.residual.reshape(2, -1)
    m = max(1, f.problem.observations // 2)
    return float(max(np.sqrt(np.sum(r[0] ** 2) / m), np.sqrt(np.sum(r[1] ** 2) / m)))


def _result(best: _Fit, win: _Windows, floors: dict[str, float], tried: dict[int, _Fit], scanned: bool,
            structures: list[dict], timing: dict[str, float], nw_all: int, m_c_known: bool,
            base: PlantParams, clock: float, lap: Any, loop_note: dict[str, Any] | None = None
            ) -> Identification:
    pr, sol, r = best.problem, best.sol, best.residual
    p = pr.p
    J = sol.jac if sol.jac is not None and sol.jac.shape[0] == len(r) else pr.jac(sol.x)
    J = J.toarray() if hasattr(J, "toarray") else J
    dof = max(1, pr.observations - J.shape[1])
    s2 = max(best.rss / dof, 1.0)  # whitened: never below the measurement noise's variance
    cov_full, unidentifiable = _covariance(J, s2, p, pr.fit)
    cov = cov_full * np.outer(pr.scale, pr.scale)
    params = best.params
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sig = np.where([f in unidentifiable for f in pr.fit], np.inf, sig)
    est = {f: getattr(params, f) for f in pr.fit}
    lo = {f: max(est[f] - 1.96 * s, 0.0) for f, s in zip(pr.fit, sig, strict=True)}
    hi = {f: est[f] + 1.96 * s for f, s in zip(pr.fit, sig, strict=True)}
    rel = {f: float(s / est[f]) if est[f] > 0 else math.inf for f, s in zip(pr.fit, sig, strict=True)}
    delay_ci = None
    scan = {}
    if scanned:
        # profile interval over the delays fitted on every window (the best and its neighbours):
        # those whose cost is within chi2(1, 95 %) = 3.84 s^2 of the best
        ok = [d for d, f in tried.items() if f.rss <= best.rss + 3.84 * s2]
        ts_phys = base.timestep
        delay_ci = (min(ok) * ts_phys, max(ok) * ts_phys) if ok else None
        scan = {d: 0.5 * f.rss for d, f in sorted(tried.items())}
    combos = _combination_intervals(params, pr.fit, cov, delay_ci, unidentifiable)
    R = r.reshape(2, len(win.theta0), win.n)
    obs = pr.win.observed()
    per_n = np.maximum(obs.sum(axis=1), 1.0)
    per_th = np.sqrt(np.sum((R[0] / pr.w[0]) ** 2, axis=1) / per_n)
    per_x = np.sqrt(np.sum((R[1] / pr.w[1]) ** 2, axis=1) / per_n)
    lap("intervals")
    return Identification(params, est, lo, hi, rel,
                          float(np.sqrt(np.sum((R[0] / pr.w[0]) ** 2) / per_n.sum())),
                          float(np.sqrt(np.sum((R[1] / pr.w[1]) ** 2) / per_n.sum())),
                          len(win.theta0), win.n * win.ts, win.ts, scan,
                          tuple(per_th.tolist()), tuple(per_x.tolist()), floors["theta"], floors["x_c"],
                          unidentifiable, combinations=combos, scale="m_c" if m_c_known else "relative",
                          structure={"inner_loop": params.inner_loop,
                                     "actuation_delay": params.actuation_delay,
                                     "criterion": "BIC = N ln(RSS/N) + k ln N of the noise-whitened residual "
                                     "(N residuals, k unknowns incl. the window start states); delay: the "
                                     "smallest RSS of short fits on the scan's windows (same k), then "
                                     "refined on all; loop: the linear start's PI cart equation "
                                     f"first when it leaves < {PI_LINEAR_RATIO:g} x the P one's RSS, the "
                                     f"other loop too when the first leaves > {PI_TRY_RATIO:g} x the "
                                     "noise (each with its own delay scan; fitted on every window unless "
                                     f"its scan leaves > {STRUCTURE_SCAN_RATIO:g} x the first's RSS on the "
                                     "same windows), the smaller BIC kept",
                                     "candidates": structures,
                                     **(loop_note or {})},
                          timing=dict(timing), windows_available=nw_all)


def _covariance(J: np.ndarray, s2: float, p: int, fit: tuple[str, ...]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Covariance of the first ``p`` unknowns (the others marginalised) and the unidentifiable fitted
    fields (directions of the Jacobian below :data:`IDENTIFIABLE_RCOND`). A Jacobian that is not
    finite (a rollout that diverged near the optimum) determines nothing: every interval unbounded."""
    if not np.all(np.isfinite(J)) or not math.isfinite(s2):
        return np.full((p, p), np.inf), tuple(fit)
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    small = sv < IDENTIFIABLE_RCOND * (sv[0] if sv.size and sv[0] > 0 else 1.0)
    cov = (vt[~small, :p].T / sv[~small] ** 2) @ vt[~small, :p] * s2
    blind = np.sum(vt[small, :p] ** 2, axis=0) if small.any() else np.zeros(p)
    bad = tuple(f for f, w in zip(fit, blind, strict=True) if w > 1e-3)
    return cov, bad
