"""The batch SNF's control period in compiled code (numba): :meth:`SNFPlant.step
<cartpole_mj.plant.snf.SNFPlant.step>` on ``(B,)`` arrays, the same arithmetic in the same order.

Every expression of the numpy path is written here element by element with its operands in the same
order and the same association (``a * sin(th) - b * cos(th) * v - c * w`` is
``((a sin th) - ((b cos th) v)) - (c w)`` in both), without fast-math, so each element gets the same
IEEE operations: the states are bit for bit those of the numpy path (tested on held-out plants, with
and without end stops, NaN included) where ``numpy.sin``/``cos`` are the C library's (checked by the
test on the machine it runs on). On 256 runs one period costs about a tenth of the numpy path's ~90
array operations (issue 25: most of the robust preset's basin estimate).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["snf_batch_period"]


@njit(cache=True, error_model="numpy", nogil=True)
def snf_batch_period(th: np.ndarray, x: np.ndarray, w: np.ndarray, u: np.ndarray, v_cmd: np.ndarray,
                     a: float, b: float, c: float, h: float, substeps: int, stop: float,
                     has_stop: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One control period of ``B`` SNF runs: ``substeps`` RK4 steps of ``h`` on ``(theta, theta_dot)``,
    the cart exact, the end stops at ``+-stop`` when ``has_stop`` (module :mod:`cartpole_mj.plant.snf`).
    Returns new arrays ``(theta, x_c, theta_dot, x_c_dot)``."""
    n = th.shape[0]
    th_o, x_o, w_o, u_o = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    hh = 0.5 * h
    hhh = 0.5 * h * h
    for i in range(n):
        t_, xc, ww, uu, vc = th[i], x[i], w[i], u[i], v_cmd[i]
        for _ in range(substeps):
            v = vc
            if has_stop and ((xc >= stop and vc > 0.0) or (xc <= -stop and vc < 0.0)):
                v = 0.0
            k1w = a * math.sin(t_) - b * math.cos(t_) * v - c * ww
            th2 = t_ + hh * ww
            w2 = ww + hh * k1w
            k2w = a * math.sin(th2) - b * math.cos(th2) * v - c * w2
            th3 = t_ + hh * w2
            w3 = ww + hh * k2w
            k3w = a * math.sin(th3) - b * math.cos(th3) * v - c * w3
            th4 = t_ + h * w3
            w4 = ww + h * k3w
            k4w = a * math.sin(th4) - b * math.cos(th4) * v - c * w4
            t_ = t_ + h * (ww + 2.0 * w2 + 2.0 * w3 + w4) / 6.0
            ww = ww + h * (k1w + 2.0 * k2w + 2.0 * k3w + k4w) / 6.0
            xc = xc + h * uu + hhh * v
            uu = uu + h * v
            if has_stop and abs(xc) > stop:
                ww = ww + b * math.cos(t_) * uu
                xc = stop if xc > stop else -stop
                uu = 0.0
        th_o[i], x_o[i], w_o[i], u_o[i] = t_, xc, ww, uu
    return th_o, x_o, w_o, u_o
