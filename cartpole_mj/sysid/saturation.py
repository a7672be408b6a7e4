"""Does a recording drive the rig into its force (current) limit? A cheap check before the fit.

A PI velocity drive that saturates makes the identification hard: at its limit the drive's force no
longer follows ``kv (u - x_d) + ki e`` (EQUATIONS.md section 2 with the PI loop), the integral winds
up to its anti-windup clamp, and the fit must place a kink (``force_limit``) that trades off against
the masses, ``ki`` and the rail's friction. Measured on the ``pi_loop`` drive of
``experiments/calibrate_hidden.py`` (``ki = 3000``, 12-N limit, saturated in 2.3 % of the rows of the
default excitation): the fit of the whole 20-s recording ends good by its residual (1.73 x the floor)
but with the mass ratio 10.9 % and the rail's Coulomb friction per mass 33 % off, its force limit 3 %
low; the same drive excited below its limit is identified within 0.005 % (``pi_rod_delay``,
docs/guide/rig.md). So ``cartpole-mj calibrate`` checks each excitation with :func:`drive_saturation`
and, when the drive saturated, excites again more gently (:func:`gentler_speed`) and identifies on
the recording that stays below the limit; the limit itself is then fitted alone on the saturated
recording, everything else held (:mod:`cartpole_mj.calibrate.workflow`).

The check is the linear start of :mod:`cartpole_mj.sysid.linear` with the PI loop (its saturation
share: rows where the force the PI law demands exceeds the force the motion implies, in runs) plus
the peak of that implied force, ``M x_dd + r2 x_d + F_c sgn(x_d) + m h (cos(theta) theta_dd -
sin(theta) theta_d^2)`` on Savitzky-Golay derivatives with the start's parameters (the same scale as
its ``force_limit``: relative to the base's ``m_c``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cartpole_mj.core.params import PlantParams
from cartpole_mj.sysid.recording import check_recording

__all__ = ["GENTLE_MARGIN", "LINEAR_MISFIT", "Saturation", "drive_saturation", "gentler_speed",
           "implied_peak"]

GENTLE_MARGIN = 0.7
"""A gentler excitation aims at a peak implied force of this fraction of the estimated force limit
(the estimate runs low, :data:`cartpole_mj.sysid.identify.FORCE_UP`: the margin is larger than it
looks)."""
LINEAR_MISFIT = 1e-3
"""A recording whose cart equation (the linear start's, P or PI loop, the better) leaves more than this
fraction of the cart's speed variance unexplained is treated as saturated even where no saturated
runs are found: a drive at its limit for much of the time breaks the PI start itself (measured on
20-s, 1-kHz excitations: at most 1.5e-6 on P drives, PI drives below their limit, a 20-ms delay,
short and long pendulums; 0.098 on a PI drive with a 10-N limit, at it in 55 % of the rows, whose
saturated runs the start does not find)."""
PEAK_QUANTILE = 0.999
"""Quantile of ``|implied force|`` taken as its peak (the noise of a second derivative: not the max)."""


@dataclass(frozen=True)
class Saturation:
    """Result of :func:`drive_saturation`.

    Attributes
    ----------
    share : fraction of the rows at which the drive is at its limit (0: none found, or no PI start that
        leaves less than ``PI_LINEAR_RATIO`` x the P start's residual: a P drive).
    force_limit : the linear start's estimate of the limit [N, relative to the base's ``m_c``] where
        ``share > 0``, else None.
    peak_force : the peak force the motion implies [N, same scale].
    plant : the start plant the peak was computed with (the linear start's, PI where one is physical).
    misfit : the cart equation's residual sum of squares over the sum of the squared cart speeds
        (the smaller of the P and PI starts' at their best delays).
    """

    share: float
    force_limit: float | None
    peak_force: float
    plant: PlantParams | None = None
    misfit: float = 0.0

    def saturated(self, minimum: float) -> bool:
        """At the limit in at least ``minimum`` of the rows
        (:data:`~cartpole_mj.sysid.identify.SATURATION_MIN`)."""
        return self.share >= minimum or self.misfit > LINEAR_MISFIT

    def as_dict(self) -> dict[str, float | None]:
        return {"share": self.share, "force_limit": self.force_limit, "peak_force": self.peak_force,
                "misfit": self.misfit}


def implied_peak(cols: dict[str, np.ndarray], p: PlantParams) -> float:
    """The peak (:data:`PEAK_QUANTILE`) of the force the recorded motion implies with the plant ``p``
    (module docstring): on a recording that saturated the drive, with ``p`` identified below the
    limit, an estimate of the limit (the motion there is the limit's); else the largest force the
    recording asked of the drive."""
    from cartpole_mj.sysid.linear import FILTER_SECONDS

    ts = check_recording(cols, p).control_period
    return _implied_peak(cols, p, ts, max(7, round(FILTER_SECONDS / ts) | 1))


def _implied_peak(cols: dict[str, np.ndarray], p: PlantParams, ts: float, k: int) -> float:
    from cartpole_mj.sysid.linear import _EPS_X, _filter

    th, x = np.asarray(cols["theta"], float), np.asarray(cols["x_c"], float)
    thf, w, wd = _filter(th, k, 0, ts), _filter(th, k, 1, ts), _filter(th, k, 2, ts)
    v, vd = _filter(x, k, 1, ts), _filter(x, k, 2, ts)
    m = p.pendulum_mass
    f = ((p.m_c + m) * vd + p.r2 * v + p.rail_friction * np.tanh(v / _EPS_X)
         + m * p.com_distance * (np.cos(thf) * wd - np.sin(thf) * w * w))
    f = np.abs(f[k:len(f) - k])
    return float(np.quantile(f, PEAK_QUANTILE)) if f.size else 0.0


def drive_saturation(cols: dict[str, np.ndarray], base: PlantParams | None = None,
                     max_delay: float = 0.02) -> Saturation:
    """Check one recording (positions and ``v_bar``) for a drive at its force limit (module docstring).

    Parameters
    ----------
    cols : the columns ``t, theta, x_c, v_bar``.
    base : the known plant (scale ``m_c``, ``l``; default :class:`PlantParams` ``()``).
    max_delay : longest actuation delay [s] of the linear start's candidates (physics timesteps).
    """
    from cartpole_mj.sysid.fit_names import PI_LINEAR_RATIO
    from cartpole_mj.sysid.linear import FILTER_SECONDS, linear_fit

    base = base or PlantParams()
    ts = check_recording(cols, base).control_period
    candidates = tuple(range(round(max_delay / base.timestep) + 1))
    lin = linear_fit([cols], base, ts, candidates, length="auto", pi=True)
    k = max(7, round(FILTER_SECONDS / ts) | 1)
    x = np.asarray(cols["x_c"], float)
    speed2 = max(float(np.sum(np.diff(x) ** 2)) / ts**2, 1e-300)
    misfit = min([*lin.delay_cost.values(), *lin.pi_cost.values()], default=0.0) / speed2
    if not lin.pi_cost or min(lin.pi_cost.values()) >= PI_LINEAR_RATIO * min(lin.delay_cost.values(),
                                                                              default=math.inf):
        # no physical PI start, or one that fits no better than the P start (identify's rule): a P
        # drive, whose PI start's "saturated" rows are misfit (a P drive with a 16-20 ms delay: 0.4-0.9 %
        # of the rows with a PI start 27 x worse than the P one); the P one's plant for the peak
        return Saturation(0.0, None, _implied_peak(cols, lin.params, ts, k), lin.params, misfit)
    d = min(lin.pi_cost, key=lin.pi_cost.__getitem__)
    start = lin.pi_starts[d]
    share = float(lin.saturation)
    limit = float(start.force_limit) if share > 0 else None
    return Saturation(share, limit, _implied_peak(cols, start, ts, k), start, misfit)


def gentler_speed(speed: float, check: Saturation, limit: float | None, margin: float = GENTLE_MARGIN,
                  fallback: float = 0.6) -> float:
    """The speed bound of the next excitation: ``speed`` scaled so that the peak implied force comes to
    ``margin x limit`` (forces scale with the excitation: its accelerations are bound by its speed and
    its ramps scale with it, :func:`cartpole_mj.sysid.excite.multisine_reference`). When the recording
    saturated, its implied peak is clipped at the limit and says nothing of the demand: the bound
    is then also at most ``fallback x speed``.

    Parameters
    ----------
    speed : the speed bound of the recording ``check`` was made on [m/s].
    check : its :func:`drive_saturation`.
    limit : the force limit estimate (of the first saturated recording) [N].
    """
    factor = fallback
    if limit is not None and math.isfinite(limit):
        factor = margin * limit / max(check.peak_force, 1e-9)
    if check.share > 0 or check.misfit > LINEAR_MISFIT:
        factor = min(factor, fallback)
    return speed * min(factor, 1.0)
