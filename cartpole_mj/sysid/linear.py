"""The start of the identification: least squares of the cart-pole's equations on filtered positions.

The nonlinear fit (:mod:`cartpole_mj.sysid.identify`) needs a start close enough to the answer that
its local solver does not stop in a wrong valley (a slow loop with no delay looks like a fast one
with delay). The equations of motion are *linear in the identifiable combinations*
(:mod:`cartpole_mj.sysid.combinations`), EQUATIONS.md section 2 with the rod (``m = m_p + m_rod``,
``h`` the centre of mass, ``I`` the pivot inertia, ``M = m_c + m``), the P velocity loop and both
frictions:

    pendulum:  theta_dd = (g / l_eq) sin(theta) - (1 / l_eq) cos(theta) x_dd
                          - (b / I) theta_d - (tau_c / I) sgn(theta_d)
    cart:      x_d = kv/(kv + r2) u(t - delay) - M/(kv + r2) x_dd - F_c/(kv + r2) sgn(x_d)
                     - m h/(kv + r2) (cos(theta) theta_dd - sin(theta) theta_d^2)

(the cart's equation solved for its speed: its regressors are smoother than the speed error
``u - x_d`` of a stiff loop, a few mm/s, would be as the target).
so with the velocities and accelerations from a Savitzky-Golay filter of the recorded positions,
each equation is one linear least-squares problem (the sign as ``tanh(v / eps)``, the command
smoothed by the same filter as the accelerations, so both sides see the same low-pass). Delay and
loop lag are confounded to first order (``u(t - d) - tau u'(t - d) ~ u(t - d - tau)`` with
``tau = M / (kv + r2)``): the fit sees their sum well, the split poorly. So one start is made per
candidate delay (a whole number of physics timesteps), each consistent with that delay (its
``tau`` is the rest of the latency), and the nonlinear fit decides between them. The
combinations map back onto :class:`PlantParams` with ``m_c`` (the scale) and ``l`` (pivot to the
tip mass) from the base plant: ``l_eq / l`` fixes the rod's share of the pendulum mass (tip mass at
``l`` plus a uniform rod), ``m h / M`` then the pendulum mass. That needs ``2/3 l <= l_eq <= l``
(a bare rod to a point mass). Where ``l`` is not measured (``length="auto"``) and the recorded
``l_eq`` is outside the base's reach (:func:`length_in_reach`), ``l`` itself is estimated instead,
with the base's rod mass held (the default plant's 0: the *equivalent point mass*, ``l = l_eq``);
the motion cannot tell the rod's share from a shorter point mass (it sees ``l_eq = I / (m h)`` and
``m h / M`` only), so that share is a stated convention, not an estimate.

The estimates are biased (the filter's lag, the noise in a second derivative, the sign function
near rest), which is why they are only the nonlinear fit's start.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from cartpole_mj.core.params import ParameterError, PlantParams

__all__ = ["REACH", "LinearFit", "length_in_reach", "linear_fit"]

FILTER_SECONDS = 0.041
"""Savitzky-Golay window [s] of the derivatives (at least 7 samples)."""
MAX_ROWS = 400_000
"""Rows of each recording the linear fit uses (its first ones): enough for a start."""
REACH = (2.0 / 3.0 + 0.01, 0.99)
"""``l_eq / l`` for which a base's ``l`` can be kept (tip mass plus uniform rod): a bare rod gives 2/3,
a point mass 1; the margins keep the rod's share away from the ends, where the fit would sit on a
bound (a point mass within 1 % of ``l`` is fitted as one, with ``l = l_eq``)."""
_EPS_X, _EPS_TH = 0.01, 0.02
"""Speeds [m/s], [rad/s] below which ``tanh(v / eps)`` stands for a sign that is not yet settled."""


@dataclass(frozen=True)
class LinearFit:
    """Result of :func:`linear_fit`.

    Attributes
    ----------
    params : the start plant of the best candidate delay (the base with the estimated fields).
    delay_steps : that candidate [physics timesteps].
    delay_cost : cart-equation residual sum of squares per candidate delay [timesteps].
    coefficients : the raw regression coefficients of the best candidate (``pendulum``: g/l_eq,
        -1/l_eq, -b/I, -tau_c/I; ``cart``: kv/(kv+r2), -M/(kv+r2), -F_c/(kv+r2), -m h/(kv+r2)).
    starts : the start plant of every candidate delay whose fit is physical (a positive lag).
    l_eq : the equivalent length of the pendulum regression, ``g`` over its first coefficient [m]
        (nan if not physical).
    length_fitted : ``l`` is estimated (``length="auto"`` and ``l_eq`` outside the base's reach, or
        ``length="fit"``): the starts carry it, with the base's ``m_rod`` held.
    pi_starts : with ``pi=True``: the PI-loop start plant of every candidate delay (``ki`` from the
        integral regressor, ``force_limit`` where the drive saturates, see :attr:`saturation`).
    pi_cost : with ``pi=True``: the PI cart-equation residual sum of squares per candidate delay.
    saturation : with ``pi=True``: the fraction of rows at which the PI start of the best PI
        candidate demands clearly more force than the cart's motion implies (the drive at its limit).
    """

    params: PlantParams
    delay_steps: int
    delay_cost: dict[int, float]
    coefficients: dict[str, tuple[float, ...]]
    starts: dict[int, PlantParams]
    l_eq: float = float("nan")
    length_fitted: bool = False
    pi_starts: dict[int, PlantParams] = dataclasses.field(default_factory=dict)
    pi_cost: dict[int, float] = dataclasses.field(default_factory=dict)
    saturation: float = 0.0
    saturated_rows: tuple[np.ndarray, ...] = ()
    """With ``pi=True`` and a physical PI start: per recording, a boolean per row, True where that
    start finds the drive at its limit (the rows of :attr:`saturation`) or near it (:data:`NEAR_LIMIT`);
    rows past :data:`MAX_ROWS` and the filter's edges False: not looked at."""


def length_in_reach(l_eq: float, l: float) -> bool:
    """Whether a pendulum of equivalent length ``l_eq`` can be a tip mass plus a uniform rod of the
    length ``l`` (``l_eq / l`` within :data:`REACH`)."""
    return math.isfinite(l_eq) and REACH[0] <= l_eq / l <= REACH[1]


def _filter(x: np.ndarray, k: int, deriv: int, ts: float) -> np.ndarray:
    from scipy.signal import savgol_filter

    return savgol_filter(x, k, 3, deriv=deriv, delta=ts)


def _command(v_bar: np.ndarray, ts: float, delay: float, fine: int = 10) -> np.ndarray:
    """The held command acting around each sample time, averaged over one period: ``v_bar[k]`` acts on
    ``[t_k + delay, t_(k+1) + delay)``."""
    n = len(v_bar)
    offsets = ((np.arange(fine) + 0.5) / fine - 0.5) * ts
    t = np.arange(n)[:, None] * ts + offsets[None, :]
    idx = np.floor((t - delay) / ts + 1e-9).astype(int)
    return v_bar[np.clip(idx, 0, n - 1)].mean(axis=1)


def linear_fit(recordings: list[dict[str, np.ndarray]], base: PlantParams, control_period: float,
               delay_steps: tuple[int, ...] = (0,), length: str = "base", pi: bool = False
               ) -> LinearFit:
    """The start plant from the linearised-in-parameters equations (module docstring).

    Parameters
    ----------
    recordings : column dicts (``t``, ``theta``, ``x_c``, ``v_bar``), rows already checked.
    base : supplies ``m_c`` (the scale), ``l``, ``g`` and every field not estimated.
    control_period : ``Ts`` [s] of the recordings.
    delay_steps : candidate actuation delays [physics timesteps of ``base``].
    length : ``"base"`` (``l`` is the base's: measured), ``"fit"`` (``l`` estimated, the base's
        ``m_rod`` held) or ``"auto"`` (``"fit"`` when the recorded ``l_eq`` is outside the base's reach,
        :func:`length_in_reach`; else ``"base"``).
    pi : also fit the PI loop's cart equation (:func:`_pi_start`): ``pi_starts``, ``pi_cost``,
        ``saturation``.
    """
    if length not in ("base", "fit", "auto"):
        raise ParameterError("length", f"must be base, fit or auto, got {length!r}")
    ts = control_period
    k = max(7, round(FILTER_SECONDS / ts) | 1)
    rows_p, y_p, rows_c, y_c, extra = [], [], [], [], []
    used: list[int] = []  # the recordings fitted (a too short one is skipped)
    for index, cols in enumerate(recordings):
        n = min(len(cols["t"]), MAX_ROWS)
        if n < 3 * k:
            continue
        th, x = np.asarray(cols["theta"][:n], float), np.asarray(cols["x_c"][:n], float)
        u = np.nan_to_num(np.asarray(cols["v_bar"][:n], float))
        thf = _filter(th, k, 0, ts)
        w, v = _filter(th, k, 1, ts), _filter(x, k, 1, ts)
        wd, vd = _filter(th, k, 2, ts), _filter(x, k, 2, ts)
        keep = slice(k, n - k)  # the filter's edges and the last row (its command is unused)
        s, c = np.sin(thf), np.cos(thf)
        rows_p.append(np.column_stack([s, c * vd, w, np.tanh(w / _EPS_TH)])[keep])
        y_p.append(wd[keep])
        rows_c.append(np.column_stack([np.zeros_like(v), vd, np.tanh(v / _EPS_X), c * wd - s * w * w])[keep])
        y_c.append(v[keep])
        extra.append((u, k, keep, x))
        used.append(index)
    if not rows_p:
        raise ParameterError("RECORDING", f"too short for the linear start fit ({3 * k} rows needed)")
    A_p, b_p = np.concatenate(rows_p), np.concatenate(y_p)
    a = np.linalg.lstsq(A_p, b_p, rcond=None)[0]
    l_eq = float(base.g / a[0]) if a[0] > 0 else math.nan
    fit_l = length == "fit" or (length == "auto" and math.isfinite(l_eq)
                                and not length_in_reach(l_eq, base.l))
    A_c, b_c = np.concatenate(rows_c), np.concatenate(y_c)
    costs: dict[int, float] = {}
    commands: dict[int, list[np.ndarray]] = {}  # each delay's held command per recording (P and PI starts)
    best: tuple[float, int, np.ndarray] | None = None
    starts: dict[int, PlantParams] = {}
    for d in delay_steps:
        commands[d] = [_command(u, ts, d * base.timestep) for u, _, _, _ in extra]
        ucol = np.concatenate([_filter(c, kk, 0, ts)[keep] for c, (_, kk, keep, _) in
                               zip(commands[d], extra, strict=True)])
        A = A_c.copy()
        A[:, 0] = ucol
        coef, *_ = np.linalg.lstsq(A, b_c, rcond=None)
        r = b_c - A @ coef
        costs[d] = float(r @ r)
        if coef[1] < 0:  # a positive lag: a physical start
            starts[d] = _to_params(base, a, coef, d, fit_l)
        if best is None or costs[d] < best[0]:
            best = (costs[d], d, coef)
    assert best is not None
    _, d, cc = best
    pi_starts: dict[int, PlantParams] = {}
    pi_cost: dict[int, float] = {}
    saturation = 0.0
    saturated_rows: tuple[np.ndarray, ...] = ()
    if pi:
        best_pi = math.inf
        for dd in delay_steps:
            got = _pi_start(base, a, A_c, b_c, extra, ts, dd, fit_l, commands.get(dd))
            if got is None:
                continue
            pi_cost[dd], start, sat, sat_rows = got
            pi_starts[dd] = start
            if pi_cost[dd] < best_pi:
                best_pi, saturation = pi_cost[dd], sat
                flags = [np.zeros(len(c["t"]), dtype=bool) for c in recordings]
                at = 0
                for index, (_, _, keep, x) in zip(used, extra, strict=True):
                    rows = np.arange(len(x))[keep]
                    flags[index][rows] = sat_rows[at:at + len(rows)]
                    at += len(rows)
                saturated_rows = tuple(flags)
    return LinearFit(starts.get(d, dataclasses.replace(base, actuation_delay=d * base.timestep)), d, costs,
                     {"pendulum": tuple(float(v) for v in a), "cart": tuple(float(v) for v in cc)}, starts,
                     l_eq, fit_l, pi_starts, pi_cost, saturation, saturated_rows)


SEGMENT_SECONDS = 1.0
"""Length [s] of the segments that get their own integral offset in the PI start (the integral's
unknown start and every anti-windup clamp shift it by a constant)."""
OUTLIER_SIGMAS = 5.0
"""Rows whose cart-equation residual exceeds this many robust sigmas are left out of the PI start
(with the filter's length around them): a drive at its limit breaks the equation there."""
SATURATION_MARGIN = 0.25
"""A row counts as saturated when the PI start demands more than ``1 + SATURATION_MARGIN`` x the
force the cart's motion implies, near the largest implied force (:func:`_pi_start`)."""


NEAR_LIMIT = 0.8
"""Rows whose implied force is at least this fraction of the start's force-limit estimate (in runs)
count as near the limit: with the saturated runs they are :attr:`LinearFit.saturated_rows`, the rows a
fit without the limit leaves out (:data:`cartpole_mj.sysid.identify.SATURATED_WINDOWS`). Measured on
8 s of the ``stiff_saturating`` drive (10-N limit): the demand test flags 8.8 % of the rows on exact
positions but 0.96 % on noisy ones, and the fit on the rest was poor (10.9 x the floor)."""


def _runs(flags: np.ndarray, length: int) -> np.ndarray:
    """``flags`` kept only in runs of at least ``length`` consecutive rows (a drive at its limit stays
    there for a while; the noise of a second derivative flags scattered rows)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    out = np.zeros_like(flags)
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a >= length:
            out[a:b] = True
    return out


def _lsq(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least squares through the (column-scaled) normal equations: a few columns and many rows, so
    this is far cheaper than a QR of the whole matrix, and accurate enough for a start."""
    s = np.sqrt(np.einsum("ij,ij->j", A, A))
    s[s == 0] = 1.0
    As = A / s
    return np.linalg.lstsq(As.T @ As, As.T @ b, rcond=None)[0] / s


def _lsq_offsets(A: np.ndarray, b: np.ndarray, group: np.ndarray, use: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of ``b ~ A coef + offset[group]`` over the rows ``use``: ``(coef, offset)`` (a
    group without a used row gets offset 0). The same solution as one indicator column per group
    (Frisch-Waugh-Lovell: the columns and the target demeaned within each group), without the
    ``rows x groups`` matrix those columns make: that grew as the square of the recording's length
    (one group per :data:`SEGMENT_SECONDS`; 300 000 rows: 300 groups, a 300 000 x 300 matrix per pass
    and candidate delay)."""
    g = int(group.max()) + 1 if group.size else 1
    gu = group[use]
    cnt = np.bincount(gu, minlength=g).astype(float)
    has = cnt > 0
    cnt[~has] = 1.0
    Au, bu = A[use], b[use]
    mean_a = np.stack([np.bincount(gu, weights=Au[:, j], minlength=g) for j in range(A.shape[1])], axis=1)
    mean_a /= cnt[:, None]
    mean_b = np.bincount(gu, weights=bu, minlength=g) / cnt
    coef = _lsq(Au - mean_a[gu], bu - mean_b[gu])
    offset = np.where(has, mean_b - mean_a @ coef, 0.0)
    return coef, offset


def _pi_start(base: PlantParams, a: np.ndarray, A_c: np.ndarray, b_c: np.ndarray, extra: list,
              ts: float, d: int, fit_l: bool = False, commands: list[np.ndarray] | None = None
              ) -> tuple[float, PlantParams, float, np.ndarray] | None:
    """The PI loop's start at delay ``d`` [timesteps]: ``(residual sum of squares, plant, saturation,
    saturated rows)`` (the last: a boolean per regression row)
    (``fit_l``: the pendulum mapped as in :func:`_to_params`, ``l`` from ``l_eq``).

    The cart's equation with the PI loop (``e`` the integral of the speed error, EQUATIONS.md
    section 2 with ``F = kv (u - x_d) + ki e``), solved for the speed as in :func:`linear_fit`:

        x_d = kv/(kv + r2) u + ki/(kv + r2) e - M/(kv + r2) x_dd - F_c/(kv + r2) sgn(x_d) - ...

    with ``e = int u(t - delay) dt - (x_c - x_c(0))`` exact from the positions (no velocity summed)
    and a constant offset per :data:`SEGMENT_SECONDS` segment (the integral's start and the
    anti-windup clamps). Rows where the drive saturates break the equation: the fit is repeated
    without the rows whose demanded force ``kv (u - x_d) + ki e`` exceeds the implied one
    ``M x_dd + r2 x_d + F_c sgn + m h (...)`` by :data:`SATURATION_MARGIN` (and by 4 robust sigmas
    of their difference) near its peak, for at least a filter length in a row; their
    share is ``saturation`` and the 90th percentile of the implied force over them the start of
    ``force_limit``
    (else the base's limit stays).
    """
    seg = max(1, round(SEGMENT_SECONDS / ts))
    ucols, ecols, segs, k = [], [], [], 7
    for i, (u, kk, keep, x) in enumerate(extra):
        cmd = _command(u, ts, d * base.timestep) if commands is None else commands[i]
        e = np.concatenate([[0.0], np.cumsum(cmd[:-1]) * ts]) - (x - x[0])
        ucols.append(_filter(cmd, kk, 0, ts)[keep])
        ecols.append(_filter(e, kk, 0, ts)[keep])
        segs.append(i * 10**9 + np.arange(len(x))[keep] // seg)
        k = kk
    ucol, ecol, seg_id = np.concatenate(ucols), np.concatenate(ecols), np.concatenate(segs)
    out = np.zeros(len(b_c), dtype=bool)  # rows left out: the saturated ones and their neighbours
    good = None
    for _ in range(4):
        # a new offset after every run left out (the anti-windup clamp shifts the integral there)
        wide = np.convolve(out, np.ones(2 * k + 1), mode="same") > 0
        run_starts = np.cumsum(np.diff(wide.astype(int), prepend=0) == -1)
        # one offset per (segment, run) pair; both only grow along the rows, so the pairs come in
        # sorted order and a change of either starts the next group (np.unique over the pairs, a
        # sort of every row, cost more than the regression itself)
        change = (np.diff(seg_id) != 0) | (np.diff(run_starts) != 0)
        off = np.concatenate([[0], np.cumsum(change)])
        A = np.column_stack([ucol, A_c[:, 1:], ecol])
        use = ~wide
        coef, offsets = _lsq_offsets(A, b_c, off, use)
        if not (coef[1] < 0 and coef[4] > 0):
            break  # not physical: keep the last pass that was
        res = A @ coef + offsets[off] - b_c
        r = res[use]
        good = (coef, res, use, offsets[off], float(r @ r) * len(b_c) / max(1, int(use.sum())))
        sigma = 1.4826 * float(np.median(np.abs(r)))
        new = np.abs(res) > OUTLIER_SIGMAS * sigma
        if np.array_equal(new, out):
            break
        out = new
    if good is None:
        return None
    coef, res, use, offset, cost = good
    loop = (base.m_c + base.pendulum_mass) / -coef[1]  # kv + r2 (rescaled by the pendulum below)
    demand = coef[0] * loop * (ucol - b_c) + coef[4] * loop * (ecol + offset / coef[4])
    implied = demand - loop * res  # the force the motion implies
    noise = 1.4826 * float(np.median(np.abs(loop * res[use])))
    top = np.quantile(np.abs(implied[use]), 0.999)
    sat = _runs((np.abs(demand) - np.abs(implied) > np.maximum(SATURATION_MARGIN * np.abs(implied),
                                                               3.0 * noise))
                & (np.abs(implied) > 0.5 * top), max(2, k // 2))
    start = _to_params(base, a, coef[:4], d, fit_l)
    total = start.m_c + start.pendulum_mass
    loop = total / -coef[1]
    extra_fields = {"inner_loop": "pi", "ki": float(coef[4] * loop)}
    share = float(np.mean(sat))
    near = sat
    if share > 0:
        # the filter's lag and the edges of each run pull the implied force below the limit there
        q90 = float(np.quantile(np.abs(implied[sat]), 0.9))
        extra_fields["force_limit"] = q90 * total / (base.m_c + base.pendulum_mass)
        # the rows a fit without the limit must not see: the saturated runs and every run near the
        # limit (noisy positions hide part of the saturated rows from the demand test above)
        near = sat | _runs(np.abs(implied) >= NEAR_LIMIT * q90, max(2, k // 2))
    try:
        start = dataclasses.replace(start, **extra_fields)
    except ParameterError:
        return None
    return cost, start, share, near


def _to_params(base: PlantParams, a: np.ndarray, c: np.ndarray, d: int, fit_l: bool = False) -> PlantParams:
    """Map the regression coefficients onto PlantParams (module docstring); a value that comes out
    non-finite or out of range keeps the base's. ``fit_l``: ``l`` from ``l_eq`` with the base's
    ``m_rod`` held (exact for a point mass: ``l = l_eq``; with a rod, a start the fit corrects)."""
    l, m_c, g = base.l, base.m_c, base.g
    out: dict[str, float] = {"actuation_delay": d * base.timestep}
    l_eq = g / a[0] if a[0] > 0 else base.equivalent_length
    gamma = abs(c[3] / c[1])  # m h / M
    if fit_l:
        l = h = min(max(l_eq, 0.02), 50.0)
        m = gamma * m_c / (h - gamma) if 0 < gamma < 0.95 * h else base.pendulum_mass
        m = min(max(m, 2e-3 + base.m_rod), 1e2 * m_c)
        m_rod = base.m_rod
        m_p = m - m_rod
        out["l"] = float(l)
    else:
        lam = min(max(l_eq / l, 2.0 / 3.0 + 0.01), 0.995)
        rho = (1.0 - lam) / (2.0 / 3.0 - lam / 2.0)  # the rod's share of the pendulum mass
        rho = min(max(rho, 0.02), 0.95)
        h = l * (1.0 - rho / 2.0)
        m = gamma * m_c / (h - gamma) if 0 < gamma < 0.95 * h else base.pendulum_mass
        m = min(max(m, 2e-3), 1e2 * m_c)
        m_p, m_rod = (1.0 - rho) * m, rho * m
    inertia = (m_p + m_rod / 3.0) * l * l
    total = m_c + m
    loop = total / -c[1]  # kv + r2
    out.update(m_p=m_p, m_rod=m_rod)
    cand = {"kv": c[0] * loop, "r2": (1.0 - c[0]) * loop, "rail_friction": -c[2] * loop,
            "r1": -a[2] * inertia / m_p, "hinge_friction": -a[3] * inertia}
    for name, value in cand.items():
        if math.isfinite(value) and value > 0:
            out[name] = float(value)
        elif name != "kv":
            out[name] = 0.0
    try:
        return dataclasses.replace(base, **out)
    except ParameterError:
        return dataclasses.replace(base, actuation_delay=d * base.timestep)
