"""Dry friction against the energy-based laws: the analysis behind docs/notes/rig_findings.md.

Library functions of a system passed in (a trajectory, a plant, gains), no study:

* :func:`storage_rate_terms`: the measured ``dU/dt`` of the swing-up storage (4.7) per control period
  and its four predicted terms (damping injection (4.10)+(4.15), viscous and dry hinge friction, the
  inner loop), which shows where dry friction breaks the certificate ``dU/dt <= 0``;
* :func:`breakaway_friction`: the hinge friction above which the thesis law (4.12) cannot leave the
  hanging rest (a pendulum-only estimate);
* :func:`closed_loop_linearization` and :func:`describing_function`: the upright linearisation of the
  MuJoCo plant closed by the LQR gains (shared by the three stabilisers through gain matching, (4.39)
  and Algorithm 6.1) and the describing-function estimate of the friction limit cycle;
* :func:`oscillation`, :func:`continuous_branches`: measurements of a trajectory and of a scan.

``experiments/rig_findings.py`` is the study that uses them (``tests/analysis/test_friction.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cartpole_mj.core.params import PlantParams, SwingUpGains
from cartpole_mj.design.lqr import lqr_design

__all__ = ["breakaway_friction", "closed_loop_linearization", "continuous_branches", "describing_function",
           "oscillation", "storage_rate_terms"]


def storage_rate_terms(tr: Any, plant: PlantParams, gains: SwingUpGains
                       ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Measured dU/dt of (4.7) over each control period and its four predicted terms (midpoints).

    With the pendulum equation ``l^2 theta_ddot = g l sin(theta) - l cos(theta) a - r1 theta_dot -
    tau_h / m_p`` (a = actual cart acceleration, ``tau_h = F_h sgn(theta_dot)``) and the law (4.12) +
    (4.15), whose ``D = kE (Ebar - Ebar*) beta + KV``::

        dU/dt = -(K_Delta + ky D) x_c_dot^2                                    (damping, (4.10)+(4.15))
                - kE (Ebar - Ebar*) r1 theta_dot (theta_dot + cos(theta) x_c_dot / l)      (viscous)
                - kE (Ebar - Ebar*) (F_h / m_p) sgn(theta_dot) (theta_dot + cos(theta) x_c_dot / l)  (dry)
                + D x_c_dot (a - v)                               (inner loop incl. rail friction)
    """
    ts = float(tr["t"][1] - tr["t"][0])
    th, w, xd, v, eb, u = (np.asarray(tr[k], dtype=float) for k in ("theta", "theta_dot", "x_c_dot", "v",
                                                                       "Ebar", "U"))

    def mid(a: np.ndarray) -> np.ndarray:
        return 0.5 * (a[1:] + a[:-1])

    thm, wm, xdm, e = mid(th), mid(w), mid(xd), mid(eb) - gains.Ebar_star
    d = gains.kE * e * (gains.kc - np.cos(thm) ** 2) + gains.KV
    fac = wm + np.cos(thm) * xdm / plant.l
    terms = {
        "damping": -(gains.K_Delta + gains.ky * d) * xdm ** 2,
        "viscous": -gains.kE * e * plant.r1 * wm * fac,
        "dry hinge": -gains.kE * e * (plant.hinge_friction / plant.m_p) * np.sign(wm) * fac,
        "inner loop": d * xdm * (np.diff(xd) / ts - v[:-1]),
    }
    return np.diff(u) / ts, terms


def breakaway_friction(plant: PlantParams, gains: SwingUpGains, omega0: float) -> float:
    """Hinge friction [N m] above which the law cannot leave the hanging rest from ``theta_dot(0) =
    omega0``: the pendulum-only estimate (cart following v exactly, its own terms neglected).

    Near the bottom (phi = theta - pi) the law (4.12) gives ``v = c phi`` with ``c = kE W g / D0``,
    ``W = 2 g l + Ebar*``, ``D0 = KV - kE W (kc - 1)``: a negative stiffness ``l (c - g)`` per unit mass.
    Sliding with friction ``F`` from ``phi = 0``: ``1/2 l^2 phi_dot^2 = 1/2 l (c - g) phi^2 - (F/m_p) phi
    + 1/2 l^2 omega0^2`` has a turning point, where static friction holds, iff
    ``F >= m_p l^{3/2} omega0 sqrt(c - g)``. The threshold is proportional to ``omega0``.
    """
    w = 2.0 * plant.g * plant.l + gains.Ebar_star
    d0 = gains.KV - gains.kE * w * (gains.kc - 1.0)
    c = gains.kE * w * plant.g / d0
    return plant.m_p * plant.l ** 1.5 * omega0 * math.sqrt(max(c - plant.g, 0.0))


def closed_loop_linearization(plant: PlantParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linearisation at the upright of the MuJoCo plant (P loop) closed by ``v = -K_LQR x``.

    State ``(theta, x_c, theta_dot, x_c_dot, v_bar)``. Columns of the returned input matrix: a force
    on the cart [N] and a torque on the hinge [N m]. All three stabilisers share this linearisation
    (gain matching, (4.39) and Algorithm 6.1).
    """
    k = lqr_design(plant.nominal()).K.ravel()
    mp, mc, l, g = plant.m_p, plant.m_c, plant.l, plant.g
    m = np.array([[mp * l * l, mp * l], [mp * l, mc + mp]])
    mi = np.linalg.inv(m)
    fq = np.zeros((2, 5))
    fq[0, 0], fq[0, 2] = mp * g * l, -mp * plant.r1
    fq[1, 3], fq[1, 4] = -plant.kv - plant.r2, plant.kv
    a = np.zeros((5, 5))
    a[0, 2] = a[1, 3] = 1.0
    a[2:4, :] = mi @ fq
    a[4, :4] = -k
    b = np.zeros((5, 2))
    b[2:4, 0] = mi @ [0.0, 1.0]
    b[2:4, 1] = mi @ [1.0, 0.0]
    return a, b, k


def describing_function(plant: PlantParams, which: str) -> dict[str, float]:
    """Describing-function estimate of the friction limit cycle.

    Coulomb friction ``F sgn(y)`` on the joint velocity ``y`` has the describing function
    ``N(Y) = 4 F / (pi Y)`` (Y: amplitude of y). With ``G(s)`` the loop's transfer from a force at that
    joint to ``y``, a cycle needs ``G(j w) = -1 / N``: ``w`` where ``G`` crosses the negative real axis,
    then ``Y = 4 F |G(j w)| / pi``. Returned per unit friction: period, amplitudes of theta and x_c.
    """
    a, b, _ = closed_loop_linearization(plant)
    col, out = (0, 3) if which == "rail" else (1, 2)
    ws = np.geomspace(0.05, 50.0, 4001)

    def tf(w: np.ndarray) -> np.ndarray:
        rhs = np.broadcast_to(b[:, col][:, None], (w.size, 5, 1))
        return np.linalg.solve(1j * w[:, None, None] * np.eye(5) - a, rhs)[..., 0]

    g = tf(ws)[:, out]
    s = np.flatnonzero((np.sign(g.imag[:-1]) != np.sign(g.imag[1:])) & (g.real[:-1] < 0))
    if not s.size:
        return {"period": math.nan, "theta_per_unit": math.nan, "x_c_per_unit": math.nan}
    i = int(s[0])
    w = float(ws[i] - g.imag[i] * (ws[i + 1] - ws[i]) / (g.imag[i + 1] - g.imag[i]))
    resp = tf(np.array([w]))[0]
    first = 4.0 / math.pi  # first harmonic of F sgn(y), per unit F
    return {"period": 2 * math.pi / w, "omega": w, "G": float(abs(resp[out])),
            "theta_per_unit": float(abs(resp[0]) * first), "x_c_per_unit": float(abs(resp[1]) * first)}


def oscillation(tr: Any, t0: float) -> dict[str, Any]:
    """Amplitude (half peak-to-peak) of theta and x_c after ``t0`` and the period of theta (mean
    spacing of upward crossings of its mean); ``sustained``: the last third's theta amplitude is at
    least half the first third's and above 1e-4 rad."""
    t = np.asarray(tr["t"])
    m = t >= t0
    th, xc = np.asarray(tr["theta_wrapped"])[m], np.asarray(tr["x_c"])[m]
    tt = t[m]
    thirds = np.array_split(np.arange(tt.size), 3)
    amp = [0.5 * float(np.ptp(th[i])) for i in thirds]
    c = th - th.mean()
    up = np.flatnonzero((c[:-1] < 0) & (c[1:] >= 0))
    period = float(np.diff(tt[up]).mean()) if up.size >= 3 else math.nan
    sustained = bool(amp[2] > 1e-4 and amp[2] >= 0.5 * amp[0])
    return {"theta_amp": 0.5 * float(np.ptp(th)), "x_c_amp": 0.5 * float(np.ptp(xc)),
            "period": period, "sustained": sustained, "final_theta": float(th[-1])}


def continuous_branches(x: np.ndarray, t: np.ndarray, jump: float = 0.8
                        ) -> list[tuple[float, float, float]]:
    """Pieces of ``t(x)`` without a jump > ``jump`` s: ``(x_lo, x_hi, slope dt/dx)`` each."""
    out = []
    start = 0
    for i in range(1, x.size + 1):
        if i == x.size or not (np.isfinite(t[i]) and np.isfinite(t[i - 1])
                               and abs(t[i] - t[i - 1]) <= jump):
            seg = slice(start, i)
            xs, ts = x[seg], t[seg]
            if xs.size >= 2 and np.isfinite(ts).all():
                out.append((float(xs[0]), float(xs[-1]), float(np.polyfit(xs, ts, 1)[0])))
            start = i
    return out
