"""Replay a recording's command sequence on a plant: how well does the plant predict the recording?

The yardstick of issue 11 item 3. A recording (the project's trajectory format, e.g.
``cartpole-mj run --out DIR`` -> ``DIR/trajectory.parquet``, or a rig run) holds per control period
the measured state and the command ``v_bar`` held over the next period. The recording is cut into
consecutive windows of ``window`` seconds; each window starts the plant from the recording's
(estimated) state at the window start, applies the recorded commands open loop, and compares the
predicted ``theta`` and ``x_c`` with the recorded ones one period after each command. The result is
the RMS error of each window, and their means.

Only ``t``, ``theta``, ``x_c`` and ``v_bar`` are required. Where the velocities are missing or not
finite (a rig measuring positions only) the start state's velocities are estimated from the
positions by a Savitzky-Golay derivative (:func:`estimate_velocity`), robust to noise and quantisation.

All windows run at once on a :class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant` (one run per
window). An actuation delay of ``d`` whole control periods (``d`` shorter than a window) is applied
as a shift of the recorded commands on the undelayed plant (MuJoCo's actuator delay is a pure shift
of the held control), so each window starts with the commands really in flight; the windows then
start ``d`` periods into the recording. Other delays use the plant's own buffers, which start holding
the start velocity. A PI loop's integral state at each window start is rebuilt from the recording
(:func:`pi_integral`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.schema.core import whole_multiple
from cartpole_mj.simulation.rollout import open_loop_rollout
from cartpole_mj.sysid.recording import FORMATS, check_recording, count_windows

__all__ = ["REQUIRED", "ReplayResult", "check_replay", "estimate_velocity", "load_recording", "pi_integral",
           "recording_period", "replay"]

REQUIRED = ("t", "theta", "x_c", "v_bar")
"""Columns a recording must have (velocities are optional)."""


@dataclass(frozen=True)
class ReplayResult:
    """RMS prediction errors of a replay.

    Attributes
    ----------
    rms_theta, rms_x_c : mean over the windows of each window's RMS error [rad], [m].
    window_rms_theta, window_rms_x_c : per window [rad], [m].
    window : window length [s]; control_period : the recording's period [s].
    velocities : ``"recorded"`` or ``"estimated"`` (from the positions).
    """

    rms_theta: float
    rms_x_c: float
    window_rms_theta: tuple[float, ...]
    window_rms_x_c: tuple[float, ...]
    window: float
    control_period: float
    velocities: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"rms_theta": self.rms_theta, "rms_x_c": self.rms_x_c, "windows": len(self.window_rms_theta),
                "window": self.window, "control_period": self.control_period, "velocities": self.velocities,
                "window_rms_theta": list(self.window_rms_theta), "window_rms_x_c": list(self.window_rms_x_c)}


def load_recording(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a trajectory file (``.parquet`` / ``.npz``); errors name ``RECORDING``."""
    from cartpole_mj.simulation.trajectory import Trajectory

    path = Path(path)
    if not path.is_file():
        raise ParameterError("RECORDING", f"{path}: no such file")
    if path.suffix not in FORMATS:
        raise ParameterError("RECORDING", f"{path}: unsupported format {path.suffix or '(no suffix)'!r}; "
                             f"a recording is a trajectory file ({' or '.join(FORMATS)}, as "
                             "cartpole-mj run --out / excite --out write it)")
    try:
        cols = Trajectory.load(path).columns
    except Exception as exc:  # a corrupt or foreign file: one line, never a traceback
        raise ParameterError("RECORDING", f"{path}: not a trajectory file "
                             f"({type(exc).__name__}: {exc})") from exc
    for name in REQUIRED:
        if name not in cols:
            raise ParameterError("RECORDING", f"{path}: column {name!r} missing "
                                 f"(needs {', '.join(REQUIRED)})")
    out = {}
    for k, v in cols.items():
        try:
            out[k] = np.asarray(v, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError("RECORDING", f"{path}: column {k!r} is not numeric ({exc})") from exc
    return out


def _velocity(cols: dict[str, np.ndarray], name: str, position: str, ts: float) -> tuple[np.ndarray, bool]:
    v = cols.get(name)
    if v is not None and np.all(np.isfinite(v)):
        return v, True
    return estimate_velocity(cols[position], ts), False


def estimate_velocity(position: np.ndarray, ts: float, samples: int = 31) -> np.ndarray:
    """The derivative of noisy, quantised positions: a cubic Savitzky-Golay filter over ``samples``
    periods (:func:`scipy.signal.savgol_filter`); :func:`numpy.gradient` for very short records."""
    from scipy.signal import savgol_filter

    k = min(samples, len(position) if len(position) % 2 else len(position) - 1)
    if k < 5:
        return np.gradient(position, ts)
    return savgol_filter(position, k, 3, deriv=1, delta=ts)


def recording_period(cols: dict[str, np.ndarray], params: PlantParams | None = None) -> float:
    """The control period [s] of a recording checked for ``params``
    (:func:`~cartpole_mj.sysid.recording.check_recording`; errors name ``RECORDING``)."""
    return check_recording(cols, params).control_period


def pi_integral(cols: dict[str, np.ndarray], params: PlantParams, ts: float, delay: int = 0) -> np.ndarray:
    """The PI loop's integral state ``act - x_c`` [m] in every row, rebuilt from the recording.

    ``act`` integrates the (delayed) command, ``act - x_c`` is clamped to ``+-force_limit / ki``
    once per period (the anti-windup of :mod:`cartpole_mj.plant.model`) and starts at 0, as the
    plant does at the start of a run: ``e[k+1] = clip(e[k] + Ts v_bar[k - delay] - (x_c[k+1] - x_c[k]))``.
    The position noise enters once, not summed (the differences telescope).
    """
    x = cols["x_c"]
    u = np.nan_to_num(cols["v_bar"])
    bound = params.force_limit / params.ki if params.ki > 0 else np.inf
    e = np.zeros(len(x))
    for k in range(len(x) - 1):
        cmd = u[k - delay] if k >= delay else 0.0
        e[k + 1] = min(bound, max(-bound, e[k] + ts * cmd - (x[k + 1] - x[k])))
    return e


def _plan(cols: dict[str, np.ndarray], params: PlantParams,
          window: float) -> tuple[float, int, int, int, bool, int, int]:
    """Every check of :func:`replay` before a rollout: ``(ts, rows, n, d, shift, lead, count)``."""
    info = check_recording(cols, params)
    ts = info.control_period
    if not (np.isfinite(window) and window > 0):
        raise ParameterError("window", f"must be > 0 s, got {window!r}")
    n = round(window / ts)
    if n < 1 or abs(n * ts - window) > 1e-9 * max(1.0, window):
        raise ParameterError("window", f"{window!r} s is not a whole number of control periods ({ts:g} s)")
    d = round(params.actuation_delay / ts)
    shift = d < n and abs(d * ts - params.actuation_delay) <= 1e-9 * ts
    lead = d if shift else 0
    _, count = count_windows(info, window, lead)
    if whole_multiple(ts, params.timestep) is None:
        raise ParameterError("timestep", f"the recording's control period {ts:g} s is not a whole multiple "
                             f"of the plant's physics timestep {params.timestep!r} s")
    return ts, info.rows, n, d, shift, lead, count


def check_replay(cols: dict[str, np.ndarray], params: PlantParams, window: float = 2.0) -> None:
    """Raise the error :func:`replay` would raise on these inputs, without a rollout."""
    _plan(cols, params, window)


def replay(cols: dict[str, np.ndarray], params: PlantParams, window: float = 2.0) -> ReplayResult:
    """Replay the recording ``cols`` on the MuJoCo plant ``params`` in windows of ``window`` s."""
    ts, _, n, d, shift, lead, count = _plan(cols, params, window)
    v_bar = cols["v_bar"]
    if shift and d:  # the delay as a shift of the commands: each window starts with those in flight
        params = dataclasses.replace(params, actuation_delay=0.0)
    theta_dot, rec_w = _velocity(cols, "theta_dot", "theta", ts)
    x_c_dot, rec_v = _velocity(cols, "x_c_dot", "x_c", ts)
    starts = lead + np.arange(count) * n
    x0 = ExplicitState(cols["theta"][starts], cols["x_c"][starts], theta_dot[starts], x_c_dot[starts])
    steps = starts[:, None] + np.arange(n)[None, :]
    integral0 = pi_integral(cols, params, ts, d)[starts] if params.inner_loop == "pi" else None
    # the integral state the recording implies (PI loop), not 0
    th, xc = open_loop_rollout([params] * count, ts, x0, v_bar[steps - lead], integral0)
    err_theta = np.sum((th - cols["theta"][steps + 1]) ** 2, axis=1)
    err_x = np.sum((xc - cols["x_c"][steps + 1]) ** 2, axis=1)
    rms_theta = np.sqrt(err_theta / n)
    rms_x = np.sqrt(err_x / n)
    return ReplayResult(float(rms_theta.mean()), float(rms_x.mean()), tuple(rms_theta.tolist()),
                        tuple(rms_x.tolist()), n * ts, ts, "recorded" if rec_w and rec_v else "estimated")
