"""The identification's names and limits that ``cartpole-mj identify --help`` prints, without numpy.

Here, not in :mod:`cartpole_mj.sysid.identify` (which re-exports them: one value each), so that
building the command line's parser imports neither numpy nor the records (issue 25: a light command
starts in < 0.5 s).
"""

from __future__ import annotations

__all__ = ["DEFAULT_FIT", "FITTABLE", "MAX_DELAY", "PI_LINEAR_RATIO", "POOR_RATIO"]

DEFAULT_FIT = ("m_p", "m_rod", "r1", "r2", "hinge_friction", "rail_friction", "kv")
"""Fields fitted by default, with ``ki`` for a PI loop and the actuation delay scanned (``m_c`` is
the scale and ``l`` the measured pivot-to-tip length, see :mod:`cartpole_mj.sysid.identify`)."""
MAX_DELAY = 0.02
"""Longest actuation delay [s] the default fit scans (in physics timesteps)."""
FITTABLE = ("m_p", "m_rod", "r1", "r2", "hinge_friction", "rail_friction", "kv", "ki", "force_limit")
"""Fields ``--fit`` accepts (plus ``actuation_delay``, scanned). ``l`` is fitted only by the default fit's
length rule (:func:`cartpole_mj.sysid.identify.length_rule`), in place of ``m_rod``: with both free the
fit would be singular."""
POOR_RATIO = 3.0
"""A fit is ``"poor"`` when its residual RMS exceeds this many times the recording's noise floor
(:func:`cartpole_mj.sysid.recording.noise_floor`) in ``theta`` or ``x_c``. A right model leaves only the
measurement noise, a ratio near 1 (1.02-1.09 measured: the hidden plant of ``tests/sysid/test_identify.py``,
the independent MJCF fitted with its delay); 3 means a model error whose variance is 8 times the
noise's. Measured structural mismatches: a P loop fitted to a PI drive 3.9, 4 unmodelled delay
periods 6.5, the independent MJCF fitted without its delay 8.8."""

PI_LINEAR_RATIO = 0.7
"""The linear start (:mod:`cartpole_mj.sysid.linear`) fits the cart's equation with a P and with a PI
loop; when the PI one leaves less than this fraction of the P one's residual sum of squares, the PI
structure is searched first by :func:`cartpole_mj.sysid.identify.identify`, and
:mod:`cartpole_mj.sysid.saturation` counts the rows near the limit as saturated only then (measured
on 20-s recordings: 0.01-0.46 on PI drives, 1.09-1.19 on P drives; docs/notes/sysid.md)."""
