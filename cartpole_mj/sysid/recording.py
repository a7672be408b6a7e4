"""The one check of a recording's physical sense, shared by :mod:`~cartpole_mj.sysid.identify` and
:mod:`~cartpole_mj.sysid.replay` (issue 21 item 3), and its noise floor.

A recording is the project's trajectory format (``.parquet`` or ``.npz``, :data:`FORMATS`) with the
columns ``t``, ``theta``, ``x_c``, ``v_bar`` (velocities optional). :func:`check_recording` refuses,
with one line naming the column, the row and the bound, before any rollout or fit:

* no rows, or fewer than :data:`MIN_ROWS` rows with a command;
* a non-finite ``t``, ``theta`` or ``x_c`` in a used row, a ``v_bar`` gap before the last command;
* ``t`` not strictly increasing with one constant control period (tolerance ``1e-6 Ts``), or a
  period outside ``[1e-5, 0.1] s`` (the range :class:`~cartpole_mj.schema.params.RunRules` accepts);
* a cart position outside the plant's track: ``|x_c| > (1 + TRACK_TOLERANCE) track_half_length``
  (the 5 % is the end stops' soft penetration: MuJoCo's joint limit is a spring, issue 21 item 5
  measured 0.209 m on a 0.2-m track);
* implausible magnitudes: ``|theta| > MAX_ABS_THETA``; a command beyond the plant's
  ``velocity_limit``; a step of ``x_c`` faster than ``RATE_MARGIN x velocity_limit`` or of
  ``theta`` faster than ``RATE_MARGIN x (2 sqrt(g/l) + 2 velocity_limit / l)`` (the hinge rate of a
  pendulum falling from upright plus what a full reversal of the cart at the velocity limit adds),
  each with an allowance of ten noise sigmas and two quantisation steps for the measurement
  (:func:`noise_floor`); recorded velocities, where used, against the same rates.

:func:`count_windows` is the one place a recording's length is compared with a window (and a
delay lead), so ``identify`` decides its fitting and held-out lengths before any fit.

The noise floor (:func:`noise_floor`) is the position measurement's own error, estimated from the
recording: the robust (median absolute deviation) sigma of the third differences, which remove a
smooth motion to ``x''' Ts^3`` and scale white noise by ``sqrt(20)``; at least the quantisation
step's uniform sigma ``q / sqrt(12)`` (``q`` the grid the positions lie on, if any); at least
:data:`ABSOLUTE_FLOOR` (a noise-free simulated recording: the floor of what a fit can be asked to
match).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cartpole_mj.core.params import ParameterError, PlantParams

__all__ = ["ABSOLUTE_FLOOR", "FORMATS", "MAX_ABS_THETA", "MIN_ROWS", "RATE_MARGIN", "TRACK_TOLERANCE",
           "RecordingInfo", "check_recording", "count_windows", "noise_floor"]

FORMATS = (".parquet", ".npz")
"""Recording file formats (the project's trajectory files,
:class:`~cartpole_mj.simulation.trajectory.Trajectory`)."""
MIN_ROWS = 3
"""Fewest rows with a command (+ the last measurement) a recording needs."""
TRACK_TOLERANCE = 0.05
"""Fraction of ``track_half_length`` a recorded cart may exceed it (soft end-stop penetration)."""
MAX_ABS_THETA = 1000.0
"""Largest plausible ``|theta|`` [rad] (159 turns from hanging)."""
RATE_MARGIN = 2.0
"""Factor over the physical rate bounds (module docstring) a recorded step may reach."""
PERIOD_RANGE = (1e-5, 0.1)
"""Plausible control periods [s] (RunRules' range)."""
ABSOLUTE_FLOOR = {"theta": 1e-4, "x_c": 1e-5}
"""Smallest noise floor [rad], [m]: a fit is not asked to match a noise-free recording better."""


@dataclass(frozen=True)
class RecordingInfo:
    """What :func:`check_recording` found.

    Attributes
    ----------
    control_period : the period [s] (``t``'s step, without the rounding of ``t = k Ts``).
    rows : rows with a command plus the last measurement (the rows a replay or a fit uses).
    """

    control_period: float
    rows: int


def _where(cols: dict[str, np.ndarray], row: int) -> str:
    t = cols["t"][row] if row < len(cols["t"]) else float("nan")
    return f"row {row} (t = {t:.6g} s)" if np.isfinite(t) else f"row {row}"


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def noise_floor(position: np.ndarray, name: str = "x_c") -> dict[str, float]:
    """The measurement noise of a position column (module docstring).

    Returns
    -------
    ``{"sigma": high-pass sigma, "step": quantisation step (0: none found), "floor": the floor}``,
    in the column's unit.
    """
    x = np.asarray(position, dtype=float)
    x = x[np.isfinite(x)]
    sigma = 0.0
    if len(x) >= 8:
        d3 = np.diff(x, 3)
        sigma = float(1.4826 * np.median(np.abs(d3 - np.median(d3))) / math.sqrt(20.0))
    step = 0.0
    if len(x) >= 2:
        d = np.abs(np.diff(x))
        nz = d[d > 0]
        if nz.size:
            q = float(nz.min())
            k = nz / q
            if q > 0 and np.all(np.abs(k - np.round(k)) < 1e-3 * np.maximum(1.0, k)):
                step = q  # the differences are whole multiples of q: a grid
    floor = max(sigma, step / math.sqrt(12.0), ABSOLUTE_FLOOR.get(name, 0.0))
    return {"sigma": sigma, "step": step, "floor": floor}


def check_recording(cols: dict[str, Any], params: PlantParams | None = None,
                    source: str = "") -> RecordingInfo:
    """Refuse a recording that makes no physical sense for ``params`` (module docstring).

    Parameters
    ----------
    cols : the columns (:func:`cartpole_mj.sysid.replay.load_recording`).
    params : the plant the recording is meant for (track, velocity limit, pendulum; default
        :class:`PlantParams` ``()``).
    source : the file, for the messages.

    Raises
    ------
    ParameterError
        ``RECORDING: <source>: <column> ... row k ...`` (one line).
    """
    params = params or PlantParams()
    pre = f"{source}: " if source else ""

    def refuse(text: str) -> ParameterError:
        return ParameterError("RECORDING", pre + text)

    for name in ("t", "theta", "x_c", "v_bar"):
        if name not in cols:
            raise refuse(f"column {name!r} missing (needs t, theta, x_c, v_bar)")
    n_all = len(cols["t"])
    if n_all == 0:
        raise refuse("the recording has no rows")
    for name, v in cols.items():
        if np.ndim(v) != 1 or len(v) != n_all:
            raise refuse(f"column {name!r} has shape {np.shape(v)}, expected ({n_all},) like 't'")
    t, theta, x_c, v_bar = (np.asarray(cols[c], dtype=float) for c in ("t", "theta", "x_c", "v_bar"))
    fin = np.isfinite(v_bar)
    if not fin.any():
        raise refuse("column 'v_bar' has no finite command")
    rows = min(int(np.flatnonzero(fin)[-1]) + 2, n_all)
    if rows < MIN_ROWS:
        raise refuse(f"too short: {rows} row(s) with a command, needs at least {MIN_ROWS}")
    for name, v in (("t", t), ("theta", theta), ("x_c", x_c)):
        bad = ~np.isfinite(v[:rows])
        if bad.any():
            k = _first(bad)
            raise refuse(f"column {name!r} is not finite ({float(v[k])}) in {_where(cols, k)}")
    bad = ~fin[:rows - 1]
    if bad.any():
        k = _first(bad)
        raise refuse(f"column 'v_bar' has a gap ({float(v_bar[k])}) in {_where(cols, k)} before its last "
                     "command")
    steps = np.diff(t[:rows])
    if not (steps > 0).all():
        k = _first(~(steps > 0)) + 1
        raise refuse(f"column 't' is not strictly increasing at {_where(cols, k)}")
    ts = float(f"{np.median(steps):.12g}")
    off = np.abs(steps - ts) > 1e-6 * ts + 1e-9
    if off.any():
        k = _first(off) + 1
        raise refuse(f"column 't' is not evenly spaced (one row per control period {ts:g} s): the step to "
                     f"{_where(cols, k)} is {steps[k - 1]:.6g} s")
    if not PERIOD_RANGE[0] <= ts <= PERIOD_RANGE[1]:
        raise refuse(f"column 't': control period {ts:g} s outside [{PERIOD_RANGE[0]:g}, "
                     f"{PERIOD_RANGE[1]:g}] s")
    track = params.track_half_length * (1.0 + TRACK_TOLERANCE)
    out = np.abs(x_c[:rows]) > track
    if out.any():
        k = _first(out)
        raise refuse(f"column 'x_c' = {x_c[k]:.6g} m in {_where(cols, k)} is outside the track (|x_c| <= "
                     f"{track:g} m: track_half_length {params.track_half_length:g} m + "
                     f"{TRACK_TOLERANCE:.0%} end-stop give; wrong units or offset?)")
    big = np.abs(theta[:rows]) > MAX_ABS_THETA
    if big.any():
        k = _first(big)
        raise refuse(f"column 'theta' = {theta[k]:.6g} rad in {_where(cols, k)} is implausible "
                     f"(|theta| <= {MAX_ABS_THETA:g} rad)")
    vlim = params.velocity_limit
    fast = np.abs(v_bar[:rows - 1]) > vlim * (1.0 + 1e-9) + 1e-12
    if fast.any():
        k = _first(fast)
        raise refuse(f"column 'v_bar' = {v_bar[k]:.6g} m/s in {_where(cols, k)} is beyond the plant's "
                     f"velocity_limit {vlim:g} m/s")
    rate = {"x_c": RATE_MARGIN * vlim,
            "theta": RATE_MARGIN * (2.0 * math.sqrt(params.g / params.l) + 2.0 * vlim / params.l)}
    for name, v, unit in (("theta", theta, "rad"), ("x_c", x_c, "m")):
        nf = noise_floor(v[:rows], name)
        allow = rate[name] * ts + 10.0 * max(nf["sigma"], nf["floor"]) + 2.0 * nf["step"]
        jump = np.abs(np.diff(v[:rows])) > allow
        if jump.any():
            k = _first(jump) + 1
            raise refuse(f"column {name!r} jumps by {v[k] - v[k - 1]:.6g} {unit} in one period to "
                         f"{_where(cols, k)} (faster than {rate[name]:.3g} {unit}/s: a glitch, wrapped "
                         "angle or wrong units?)")
    for name, key in (("theta_dot", "theta"), ("x_c_dot", "x_c")):
        v = cols.get(name)
        if v is None:
            continue
        v = np.asarray(v, dtype=float)[:rows]
        if np.isfinite(v).all():  # used as recorded (otherwise estimated from the positions)
            fast = np.abs(v) > rate[key]
            if fast.any():
                k = _first(fast)
                raise refuse(f"column {name!r} = {v[k]:.6g} in {_where(cols, k)} is implausible "
                             f"(|{name}| <= {rate[key]:.3g})")
    return RecordingInfo(ts, rows)


def count_windows(info: RecordingInfo, window: float, lead: int = 0, what: str = "the recording",
                  minimum: int = 1) -> tuple[int, int]:
    """The periods per window and the number of whole windows of ``window`` s a recording holds
    after ``lead`` periods; refuses (``window: ...``) if fewer than ``minimum``."""
    n = round(window / info.control_period)
    count = (info.rows - 1 - lead) // n if n >= 1 else 0
    if count < minimum:
        raise ParameterError("window", f"{window!r} s is longer than {what} "
                             f"({(info.rows - 1) * info.control_period:g} s"
                             + (f" after a lead of {lead} periods" if lead else "") + ")")
    return n, count
