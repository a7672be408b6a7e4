"""numba kernels of :mod:`cartpole_mj.blocks.compiled` (imported on first use: numba loads here).

Each function repeats the float path of its block expression by expression and in the same order
(the reference is the block's own ``__call__`` / ``step``); only the ``math`` calls become numba's,
which call the same C library. Python's ``max`` / ``min`` keep their NaN behaviour (:func:`_pymax`).
``error_model="numpy"``: a division never raises (the blocks guard every denominator; the inputs
that make the reference raise, an infinite angle, are refused before: :func:`period` returns 1).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi
_HALF = 0.5 * _TWO_PI  # == math.pi
_PI = math.pi
_MODE_SWINGUP = 0
_MODE_STABILIZE = 1
_NONFINITE, _ACCEL, _VEL = 2, 4, 8

_jit = njit(cache=True, error_model="numpy", nogil=True)


@_jit
def remainder(x: float, y: float) -> float:
    """IEEE ``remainder(x, y)`` for finite ``y > 0`` (exact, as ``math.remainder``; NaN for NaN)."""
    r = np.fmod(x, y)  # exact, the sign of x
    h = 0.5 * y
    if r > h:
        r -= y  # exact (Sterbenz)
    elif r < -h:
        r += y
    elif r == h or r == -h:  # a tie: the quotient must be even
        r2 = np.fmod(x, 2.0 * y)
        if r2 > y or r2 < -y:
            r = -r
    return r


@_jit
def wrap_angle(theta: float) -> float:
    """:func:`cartpole_mj.core._math.wrap_angle` on a float."""
    w = remainder(theta, _TWO_PI)
    return _PI if w == -_PI else w


@_jit
def _pymax(a: float, b: float) -> float:
    return b if b > a else a  # Python's max(a, b)


@_jit
def _pymin(a: float, b: float) -> float:
    return b if b < a else a  # Python's min(a, b)


@_jit
def _guard(den: float, eps: float) -> tuple[float, int]:
    """:func:`cartpole_mj.core._math.guard_denominator` on a float."""
    if abs(den) >= eps:
        return den, 0
    return (-eps if den < 0.0 else eps), 1


@_jit
def _sat(x: float, bound: float) -> float:
    return bound if x > bound else (-bound if x < -bound else x)


@_jit
def _pump_command(k: np.ndarray, g: float, l: float, e: float, s: float, x_c: float, x_c_dot: float,
                  x_c_ref: float) -> float:
    """``energy_pumping._command`` on floats; ``k`` = [l_map, l, g, a_pump, k_pump, a_cart, kx, kd,
    E_target, w_rest, a_guard, x_guard, k_guard]."""
    a_pump, k_pump, a_cart, kx, kd = k[3], k[4], k[5], k[6], k[7]
    e_target, w_rest, a_guard, x_guard, k_guard = k[8], k[9], k[10], k[11], k[12]
    at_rest = (abs(s) < w_rest) & (e < -1.9 * g * l)
    sign = 1.0 if at_rest else (1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0))
    pump = a_pump if at_rest else _sat(k_pump * (e - e_target) * sign, a_pump)
    cart = _sat(kx * (x_c - x_c_ref) + kd * x_c_dot, a_cart)
    v = pump - cart
    if a_guard > 0.0:
        a, d = a_guard, x_guard
        hi = -a + k_guard * (math.sqrt(2.0 * a * _pymax(d - x_c, 0.0)) - x_c_dot)
        lo = a - k_guard * (math.sqrt(2.0 * a * _pymax(d + x_c, 0.0)) + x_c_dot)
        v = _pymin(v, _pymax(hi, -a))
        v = _pymax(v, _pymin(lo, a))
    return v


@_jit
def _explicit_swingup(k: np.ndarray, e_star: float, theta: float, x_c: float, theta_dot: float,
                      x_c_dot: float, x_c_ref: float) -> tuple[float, int]:
    """ExplicitSwingUp: _k = (l, g, kc, kE, kx, KV, K_Delta, ky, e_star, d_min, l2, gl) at k[1:13]."""
    l, g, kc, kE, kx, KV = k[1], k[2], k[3], k[4], k[5], k[6]
    K_Delta, ky, d_min, l2, gl = k[7], k[8], k[10], k[11], k[12]
    s = math.sin(theta)
    c = math.cos(theta)
    w2 = theta_dot * theta_dot
    e_err = (0.5 * (l2 * w2 + 2.0 * l * c * theta_dot * x_c_dot + kc * x_c_dot * x_c_dot)
             + gl * (c - 1.0)) - e_star
    alpha = s * (g * c - l * w2)
    den = kE * e_err * (kc - c * c) + KV
    hit = 0
    if not (den >= d_min or den <= -d_min):
        den, hit = _guard(den, d_min)
    num = K_Delta * x_c_dot + kE * e_err * alpha + kx * (x_c - x_c_ref)
    return -num / den - ky * x_c_dot, hit


@_jit
def _implicit_swingup(k: np.ndarray, e_star: float, x_p: float, y_p: float, x_c: float, xpd: float,
                      ypd: float, xcd: float, x_c_ref: float) -> tuple[float, int]:
    """ImplicitSwingUp: (l, g, kc, kE, kx, KV, K_Delta, ky, Ebar_star, d_min) at k[1:11]."""
    l, g, kc, kE, kx, KV = k[1], k[2], k[3], k[4], k[5], k[6]
    K_Delta, ky, d_min = k[7], k[8], k[10]
    inv_l2 = 1.0 / (l * l)
    vp2 = xpd * xpd + ypd * ypd
    e_err = 0.5 * (vp2 + 2.0 * xpd * xcd + kc * xcd * xcd) + g * (y_p - l) - e_star
    alpha = x_p * (g * y_p - vp2) * inv_l2
    beta = kc - y_p * y_p * inv_l2
    den, hit = _guard(kE * e_err * beta + KV, d_min)
    num = K_Delta * xcd + kE * e_err * alpha + kx * (x_c - x_c_ref)
    return -num / den - ky * xcd, hit


HISTORY = 128
"""Updates of the adaptive target one compiled stretch can record (then the reference takes over)."""
# adaptive target state in the scheme state: [8] Ebar*, [9] side, [10] pass_cos, [11] pass_energy,
# [12] last_pass, [13] n_updates, [14] history count, [16 + 2 i], [17 + 2 i]: (E_pass, Ebar*_new)
_SIDE_BAND = 0.02  # compose.adaptive.SIDE_BAND (tests/blocks/test_compiled.py checks it)
_HALF_PI = 0.5 * math.pi


@_jit
def _observe(k: np.ndarray, state: np.ndarray, c: float, phi: float, e_p: float) -> None:
    """``AdaptiveSwingUp.observe`` after ``_state``; settings at k[13:22]."""
    gamma, e_target, e_min, e_max, cos_pass = k[13], k[14], k[15], k[16], k[17]
    stall, max_raise = k[20], k[21]
    if c > state[10]:
        state[10], state[11] = c, e_p
    side = 1.0 if phi > _SIDE_BAND else (-1.0 if phi < -_SIDE_BAND else 0.0)
    if side == 0.0 or side == state[9]:
        return
    crossed_bottom = state[9] != 0.0 and abs(phi) < _HALF_PI
    state[9] = side
    if not crossed_bottom:
        return
    e_pass = state[11]
    new = state[8]
    if state[10] > cos_pass:
        new = state[8] - gamma * (e_pass - e_target)
    elif e_pass < state[12] + stall:
        new = state[8] + _pymin(gamma * (e_target - e_pass), max_raise)
    new = _pymin(e_max, _pymax(e_min, new))
    i = int(state[14])
    if i < HISTORY:  # a full history makes period() hand over first (never reached on a batch)
        state[16 + 2 * i] = e_pass
        state[17 + 2 * i] = new
        state[14] = i + 1
    state[13] += 1.0
    state[12] = e_pass
    if new != state[8]:
        state[8] = new
    state[10] = -2.0


@_jit
def law(code: int, k: np.ndarray, state: np.ndarray, theta: float, x_c: float, theta_dot: float,
        x_c_dot: float, x_c_ref: float) -> tuple[float, int]:
    """``law(x, x_c*) -> (v, status)`` of the law ``code`` with constants ``k`` (explicit ``x``;
    implicit laws map it with ``l = k[0]`` as :func:`cartpole_mj.core.coords.to_implicit`); a law
    with state of its own (the adaptive target, codes 8 and 9) keeps it in ``state``."""
    if code == 1:
        return _explicit_swingup(k, k[9], theta, x_c, theta_dot, x_c_dot, x_c_ref)
    if code == 8:  # AdaptiveSwingUp of an ExplicitSwingUp: settings k[13:24]
        lad, glad = k[22], k[23]
        c = math.cos(theta)
        phi = remainder(theta - _PI, _TWO_PI)
        e_p = 0.5 * lad * lad * theta_dot * theta_dot + glad * (c - 1.0)
        _observe(k, state, c, phi, e_p)
        if e_p < k[19]:
            return k[18], 0
        return _explicit_swingup(k, state[8], theta, x_c, theta_dot, x_c_dot, x_c_ref)
    if code == 2:  # PIDPBC: _k = (KP, KI, ka, ku_l, k0, ku_KD, l, g, k_min)
        KP, KI, ka, ku_l, k0, ku_KD, l, g, k_min = k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9]
        s = math.sin(theta)
        c = math.cos(theta)
        y_d = ka * x_c_dot - ku_l * c * theta_dot
        integral = ka * (x_c - x_c_ref) - ku_l * s
        k_theta = k0 + ku_KD * c * c
        hit = 0
        if not (k_theta >= k_min or k_theta <= -k_min):
            k_theta, hit = _guard(k_theta, k_min)
        s_term = ku_KD * (l * s * theta_dot * theta_dot - g * c * s)
        return -(KP * y_d + KI * integral + s_term) / k_theta, hit
    if code == 3:  # LQR: K
        k1, k2, k3, k4 = k[1], k[2], k[3], k[4]
        return -(k1 * wrap_angle(theta) + k2 * (x_c - x_c_ref) + k3 * theta_dot + k4 * x_c_dot), 0
    # implicit laws: r = h(q), r_dot = dh/dq q_dot with the map's l (coords.to_implicit)
    lm = k[0]
    s = math.sin(theta)
    c = math.cos(theta)
    x_p, y_p, xpd, ypd, xcd = lm * s, lm * c, lm * c * theta_dot, -lm * s * theta_dot, x_c_dot
    if code == 4:  # IDAPBC: _c
        a1, m13, dx, i11, i13, i33, i22, s_, det = k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9]
        kpsi, kk, w1, w3, wg2, g = k[10], k[11], k[12], k[13], k[14], k[15]
        den_min, s_min = k[17], k[18]
        kp = -kpsi * (s_ * x_p + dx * (x_c_ref - x_c)) / det
        mv1, mv3 = kp * w1, kp * w3
        u1 = i11 * xpd + i13 * xcd
        gu = i13 * xpd + i33 * xcd - u1
        bu = x_p * u1 + y_p * (i22 * ypd)
        wu1 = kk * (x_p * bu - gu)
        wu2 = kk * (y_p * bu)
        bmb = a1 * x_p * x_p + dx * y_p * y_p
        hit1 = 0
        if not (bmb >= den_min or bmb <= -den_min):
            bmb, hit1 = _guard(bmb, den_min)
        lam_d = (x_p * (mv1 + wu1) + y_p * (wg2 + wu2) - (xpd * xpd + ypd * ypd)) / bmb
        r1 = a1 * x_p * lam_d - mv1 - wu1
        r2 = g - wg2 - wu2 + dx * y_p * lam_d
        gr = m13 * x_p * lam_d - mv3 - kk * gu - r1
        bb = x_p * x_p + y_p * y_p
        det_s = bb + y_p * y_p
        hit2 = 0
        if not det_s >= s_min:
            det_s, hit2 = _guard(det_s, s_min)
        return (bb * gr + x_p * (x_p * r1 + y_p * r2)) / det_s, hit1 | hit2
    if code == 5:
        return _implicit_swingup(k, k[9], x_p, y_p, x_c, xpd, ypd, xcd, x_c_ref)
    if code == 9:  # AdaptiveSwingUp of an ImplicitSwingUp
        lad, glad = k[22], k[23]
        c = y_p / lad
        phi = math.atan2(-x_p, -y_p)
        e_p = 0.5 * (xpd * xpd + ypd * ypd) + glad * (c - 1.0)
        _observe(k, state, c, phi, e_p)
        if e_p < k[19]:
            return k[18], 0
        return _implicit_swingup(k, state[8], x_p, y_p, x_c, xpd, ypd, xcd, x_c_ref)
    if code == 6:  # EnergyPumpingSwingUp (explicit: the map above is unused)
        l, g = k[1], k[2]
        e = 0.5 * l * l * theta_dot * theta_dot + g * l * (c - 1.0)
        return _pump_command(k, g, l, e, theta_dot * c, x_c, x_c_dot, x_c_ref), 0
    if code == 7:  # ImplicitEnergyPumpingSwingUp
        l, g = k[1], k[2]
        e = 0.5 * (xpd * xpd + ypd * ypd) + g * (y_p - l)
        return _pump_command(k, g, l, e, xpd / l, x_c, x_c_dot, x_c_ref), 0
    return math.nan, 0


@_jit
def select(code: int, k: np.ndarray, mode: int, theta: float, x_c: float, theta_dot: float,
           x_c_dot: float, x_c_ref: float) -> int:
    """``selector(mode, x, x_c*)`` of the selector ``code`` with constants ``k``."""
    if code == 1:  # Selector: _k = (enter, leave, w_enter, x_enter, xd_enter)
        a = abs(remainder(theta, _TWO_PI))
        if mode == _MODE_SWINGUP:
            if (a <= k[0] and abs(theta_dot) <= k[2] and abs(x_c - x_c_ref) <= k[3]
                    and abs(x_c_dot) <= k[4]):
                return _MODE_STABILIZE
            return _MODE_SWINGUP
        return _MODE_SWINGUP if a >= k[1] else _MODE_STABILIZE
    # BasinSelector: _k (10), c_enter, c_exit, theta_max, theta_exit
    e0 = remainder(theta, _TWO_PI)
    e1, e2, e3 = x_c - x_c_ref, theta_dot, x_c_dot
    p00, p01, p02, p03, p11, p12, p13, p22, p23, p33 = (k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7],
                                                        k[8], k[9])
    V = (e0 * (p00 * e0 + p01 * e1 + p02 * e2 + p03 * e3) + e1 * (p11 * e1 + p12 * e2 + p13 * e3)
         + e2 * (p22 * e2 + p23 * e3) + p33 * e3 * e3)
    c_enter, c_exit, theta_max, theta_exit = k[10], k[11], k[12], k[13]
    a = abs(remainder(theta, _TWO_PI))
    if mode == _MODE_SWINGUP:
        return _MODE_STABILIZE if (c_enter >= V and a < theta_max) else _MODE_SWINGUP
    if a >= theta_max or (not c_exit >= V and a >= theta_exit):
        return _MODE_SWINGUP
    return _MODE_STABILIZE


@_jit
def integrate(state: np.ndarray, v: float, lim: np.ndarray) -> tuple[float, float, int]:
    """:meth:`cartpole_mj.blocks.integrator.Integrator.step` on a float; ``state[1]`` is ``v_bar``."""
    period, half, vmax, amax = lim[0], lim[1], lim[2], lim[3]
    status = 0
    if not math.isfinite(v):
        v = 0.0
        status = _NONFINITE
    elif v > amax:
        v = amax
        status = _ACCEL
    elif v < -amax:
        v = -amax
        status = _ACCEL
    vb = state[1]
    cmd = vb + half * v
    nxt = vb + period * v
    if nxt > vmax or nxt < -vmax:
        nxt = vmax if nxt > 0 else -vmax
        v = (nxt - vb) / period
        cmd = 0.5 * (vb + nxt)
        status |= _VEL
    state[1] = nxt
    return v, cmd, status


@_jit
def estimate(k: np.ndarray, state: np.ndarray, y0: float, y1: float, y2: float, y3: float) -> None:
    """:class:`cartpole_mj.blocks.estimator.StateObserver` (``initial`` / ``step``) into ``state[4:8]``."""
    if state[3] == 0.0:
        state[4], state[5], state[6], state[7] = y0, y1, y2, y3
        state[3] = 1.0
        return
    T, l, g, r1 = k[0], k[1], k[2], k[3]
    alpha_theta, beta_theta, alpha_x, beta_x = k[4], k[5], k[6], k[7]
    th, xc, om, u = state[4], state[5], state[6], state[7]
    v = state[2]
    s, c = math.sin(th), math.cos(th)
    a_th = (g * s - c * v) / l - (r1 / (l * l)) * om
    th_p = th + T * om + 0.5 * T * T * a_th
    om_p = om + T * a_th
    x_p = xc + T * u + 0.5 * T * T * v
    u_p = u + T * v
    r = y0 - th_p
    r = remainder(r, _TWO_PI)
    rx = y1 - x_p
    state[4] = th_p + alpha_theta * r
    state[5] = x_p + alpha_x * rx
    state[6] = om_p + (beta_theta / T) * r
    state[7] = u_p + (beta_x / T) * rx


@_jit
def period(codes: np.ndarray, gains: np.ndarray, lim: np.ndarray, state: np.ndarray, theta: float,
           x_c: float, theta_dot: float, x_c_dot: float, x_c_ref: float, out: np.ndarray,
           strict: bool = True) -> int:
    """One period of :meth:`cartpole_mj.blocks.scheme.ControlScheme.step` for one run.

    Writes ``out[:4] = (v, v_bar_command, mode, status)`` and advances ``state``. Returns 1 without
    touching anything when the reference would raise (an infinite angle: ``math.sin`` /
    ``math.remainder`` refuse it) and ``strict``, else 0 (without ``strict`` an infinite angle gives
    NaN, as numpy's functions do on the batch path).
    """
    if strict and (math.isinf(theta) or state[14] >= HISTORY):
        return 1
    est = codes[4]
    if est != 0:
        estimate(gains[3], state, theta, x_c, theta_dot, x_c_dot)
        if strict and math.isinf(state[4]):
            return 1
        sth, sxc, sthd, sxcd = state[4], state[5], state[6], state[7]
        if codes[5] != 0:
            theta, x_c, theta_dot, x_c_dot = sth, sxc, sthd, sxcd
    else:
        sth, sxc, sthd, sxcd = theta, x_c, theta_dot, x_c_dot
    mode = int(state[0])
    if codes[3] != 0:
        mode = select(codes[2], gains[2], mode, sth, sxc, sthd, sxcd, x_c_ref)
    v, hit = law(codes[mode], gains[mode], state, theta, x_c, theta_dot, x_c_dot, x_c_ref)
    v, cmd, sat = integrate(state, v, lim)
    state[0] = mode
    if est != 0:
        state[2] = v
    out[0] = v
    out[1] = cmd
    out[2] = mode
    out[3] = hit | sat
    return 0


@_jit
def batch_period(codes: np.ndarray, gains: np.ndarray, limits: np.ndarray, state: np.ndarray,
                 theta: np.ndarray, x_c: np.ndarray, theta_dot: np.ndarray, x_c_dot: np.ndarray,
                 x_c_ref: np.ndarray, out: np.ndarray) -> None:
    """:func:`period` for every run of a batch (``out`` is ``(4, B)``), not ``strict``: an infinite
    angle gives a NaN law output, which the integrator replaces by 0 (as on the numpy batch path)."""
    one = np.empty(4)
    for i in range(theta.shape[0]):
        period(codes[i], gains[i], limits[i], state[i], theta[i], x_c[i], theta_dot[i], x_c_dot[i],
               x_c_ref[i], one, False)
        for j in range(4):
            out[j, i] = one[j]
