"""Fast batch path: many MuJoCo cart-poles stepped at once, one vectorised controller call per period.

Per control period, for the whole batch of ``B`` runs:

1. the sensors (:mod:`cartpole_mj.plant.sensing`) are applied to the ``(B,)`` state arrays with the
   same kernels and noise streams as :class:`~cartpole_mj.plant.sensing.SensedPlant`;
2. the selector of Fig. 4.12 and *both* laws are evaluated once on numpy arrays (the laws accept
   arrays; laws of one class with different gains are stacked into one law whose gains are
   ``(B,)`` arrays), and ``v`` is selected by mode;
3. the integrator ``v -> v_bar`` with its saturation (:class:`~cartpole_mj.integrator.Integrator`)
   is applied vectorised, the command goes through the actuation-delay pipe, impulses are applied;
4. :class:`mujoco.batch.Batch` (one model per run through ``set_models``, a persistent thread pool)
   advances every simulation by ``Ts / timestep`` physics steps.

The physics is bit-identical to one ``mj_step`` loop per run (MuJoCo's guarantee for ``Batch``), and
every controller / integrator / sensor operation is the same IEEE operation as in the single-run
loop, but evaluated by numpy instead of ``math``: trajectories agree with :func:`cartpole_mj.simulate`
to round-off (``tests/sweep/test_batch.py``; most runs bit for bit, a few differ by 1e-15 where
``np.mod`` and ``math.fmod`` round differently), and bit for bit between runs of the same batch.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import fields, is_dataclass
from typing import Any

import mujoco
import numpy as np
from mujoco.batch import MODEL_FIELDS, Batch

from ..coords import ExplicitState, to_implicit
from ..integrator import CommandLimits, integrate_array
from ..params import PlantParams, SwingUpGains
from ..plant.model import build_model
from ..plant.mujoco_plant import substeps_for
from ..plant.sensing import NOISE_BLOCK, delay_steps, lowpass_gain
from ..scheme import ControlScheme
from ..schemes import DEFAULT_STABILIZER, DesignSpec, make_stabilizer, make_swingup
from ..selector import MODE_STABILIZE, MODE_SWINGUP, Selector
from ..simulate import with_energies
from ..trajectory import RECORDED, Trajectory
from .spec import RunSetup

__all__ = ["batch_key", "make_batch", "make_run_scheme", "run_batch", "stack"]


class _UnstackableError(TypeError):
    pass


def stack(objs: list[Any]) -> Any:
    """One object whose numeric fields are ``(B,)`` arrays where ``objs`` differ.

    ``objs`` are validated instances of one frozen dataclass (a control law, its gains, the
    selector); fields equal in all of them stay scalars. Raises ``TypeError`` if they cannot be
    stacked (different classes, or a non-numeric field that differs).
    """
    first = objs[0]
    if all(o is first for o in objs):
        return first
    if all(type(o) is type(first) for o in objs):
        try:
            if all(o == first for o in objs[1:]):
                return first
        except ValueError:
            pass
    if is_dataclass(first) and not isinstance(first, type):
        if any(type(o) is not type(first) for o in objs):
            raise _UnstackableError(f"mixed classes {sorted({type(o).__name__ for o in objs})}")
        new = copy.copy(first)
        for f in fields(first):
            object.__setattr__(new, f.name, stack([getattr(o, f.name) for o in objs]))
        return new
    if all(isinstance(o, int | float) and not isinstance(o, bool) for o in objs):
        return np.array(objs, dtype=float)
    if all(isinstance(o, tuple) for o in objs) and len({len(o) for o in objs}) == 1:
        return tuple(stack(list(col)) for col in zip(*objs, strict=True))
    raise _UnstackableError(f"cannot stack differing values of type {type(first).__name__}")


@functools.lru_cache(maxsize=256)
def _laws(scheme: str, stabilizer: str, gains: SwingUpGains, spec: DesignSpec) -> tuple[Any, Any]:
    """Swing-up and stabiliser of a design (cached: many runs of a sweep share one design)."""
    return make_swingup(scheme, gains, spec), make_stabilizer(stabilizer, spec)


def make_run_scheme(setup: RunSetup) -> ControlScheme:
    """The scheme of one scenario (design on its nominal pendulum, limits of its plant).

    Equivalent to :func:`cartpole_mj.schemes.build_scheme`, with the design cached.
    """
    c = setup.config
    p = c.plant_params
    stab = c.stabilizer or DEFAULT_STABILIZER[c.scheme]
    swing, stabilizer = _laws(c.scheme, stab, c.swingup, c.design)
    return ControlScheme(swing, stabilizer, Selector(c.selector), c.control_period,
                         CommandLimits(p.velocity_limit, p.acceleration_limit), c.design.physical.l,
                         c.mode)


@functools.lru_cache(maxsize=512)
def _model(params: PlantParams) -> mujoco.MjModel:
    """Compiled model of ``params`` (cached: repeats and controller grids share plants; read only)."""
    return build_model(params)


def _field(m: mujoco.MjModel, name: str) -> np.ndarray:
    return np.asarray(getattr(m.opt, name[4:])) if name.startswith("opt.") else getattr(m, name)


@functools.lru_cache(maxsize=1)
def _parameter_fields() -> tuple[str, ...]:
    """MjModel fields that :func:`build_model` changes when any :class:`PlantParams` value changes.

    Found once by compiling the default model and one with every parameter perturbed.
    """
    a = build_model(PlantParams())
    base = PlantParams()
    perturbed = {f.name: getattr(base, f.name) * 1.1 + 0.01 for f in fields(PlantParams)}
    perturbed["timestep"] = base.timestep * 0.5
    b = build_model(PlantParams(**perturbed))
    out = []
    for name in sorted(MODEL_FIELDS):
        try:
            x, y = np.asarray(_field(a, name)), np.asarray(_field(b, name))
        except AttributeError:
            continue
        if x.shape != y.shape:
            raise RuntimeError(f"model field {name} changes shape with the parameters")
        if not np.array_equal(x, y, equal_nan=True):
            out.append(name)
    return tuple(out)


def make_batch(models: list[mujoco.MjModel], nthread: int = 1) -> Batch:
    """A :class:`mujoco.batch.Batch` running simulation ``i`` on ``models[i]``.

    The models come from one MJCF with different parameters: the fields that differ are given
    per-simulation values copied from the compiled models (``Batch.expand``), which keeps one shared
    model in cache and is bit-identical to stepping each compiled model on its own.
    """
    batch = Batch(models[0], nsim=len(models), nthread=nthread)
    for name in _parameter_fields():
        ref = np.asarray(_field(models[0], name))
        values = [np.asarray(_field(m, name)) for m in models]
        if all(np.array_equal(ref, v) for v in values[1:]):
            continue
        arr = batch.expand(name)
        for i, v in enumerate(values):
            arr[i] = v
    return batch


def batch_key(setup: RunSetup) -> tuple[float, int, int]:
    """Runs that can share one batch: same control period, substeps and number of periods."""
    c = setup.config
    n = round(c.duration / c.control_period)
    return (c.control_period, substeps_for(c.control_period, c.plant_params.timestep), n)


class _VectorLaw:
    """Evaluate per-run laws on the batch: stacked where possible, else per group of equal laws."""

    def __init__(self, laws: list[Any], l_nominal: np.ndarray) -> None:
        self.groups: list[tuple[np.ndarray | None, Any, Any]] = []
        classes: dict[type, list[int]] = {}
        for i, law in enumerate(laws):
            classes.setdefault(type(law), []).append(i)
        whole = len(classes) == 1
        for idx_list in classes.values():
            idx = np.array(idx_list)
            members = [laws[i] for i in idx_list]
            l_sub = l_nominal[idx]
            l_map = l_sub[0] if np.all(l_sub == l_sub[0]) else l_sub
            try:
                law = stack(members)
                self.groups.append((None if whole else idx, law, _cmap(law, l_map)))
            except _UnstackableError:
                for j, i in enumerate(idx_list):
                    one = np.array([i])
                    self.groups.append((one, laws[i], _cmap(laws[i], float(l_sub[j]))))

    def __call__(self, x: ExplicitState, ref: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        v = np.empty(n)
        status = np.zeros(n, dtype=np.int64)
        for idx, law, cmap in self.groups:
            xs = x if idx is None else ExplicitState(*(c[idx] for c in x))
            rs = ref if idx is None else ref[idx]
            vv, st = law(xs if cmap is None else cmap(xs), rs)
            if idx is None:
                v[:] = vv
                status[:] = np.asarray(st, dtype=np.int64)
            else:
                v[idx] = vv
                status[idx] = np.asarray(st, dtype=np.int64)
        return v, status


def _cmap(law: Any, l: Any) -> Any:
    coords = getattr(law, "coordinates", "explicit")
    if coords == "explicit":
        return None
    return lambda x: to_implicit(x, l)


def _col(setups: list[RunSetup], get: Any) -> np.ndarray:
    return np.array([float(get(s)) for s in setups])


def run_batch(setups: list[RunSetup], nthread: int = 1, keep_models: bool = False
              ) -> list[tuple[Trajectory, ControlScheme]]:
    """Run every scenario of ``setups`` (MuJoCo plant, one :func:`batch_key`) in one batch.

    Returns, per scenario and in order, its trajectory (columns :data:`RECORDED` + derived, as
    :func:`cartpole_mj.simulate.simulate` returns them) and its control scheme.
    """
    if not setups:
        return []
    keys = {batch_key(s) for s in setups}
    if len(keys) != 1:
        raise ValueError(f"run_batch needs one control period / substeps / duration, got {keys}")
    (ts, substeps, n), = keys
    if any(s.config.plant != "mujoco" for s in setups):
        raise ValueError("the batch engine runs the mujoco plant only")
    if any(s.config.robust for s in setups):  # its adaptive swing-up keeps per-run float state
        raise ValueError("robust scenarios run through the per-run loop (sweep.runner routes them)")
    B = len(setups)
    schemes = [make_run_scheme(s) for s in setups]
    models = [_model(s.config.plant_params) for s in setups]
    batch = make_batch(models, nthread)
    qpos, qvel = batch.bind("qpos"), batch.bind("qvel")
    ctrl = batch.bind("ctrl")
    force = batch.bind("actuator_force")

    # --- reset (as MuJoCoPlant.reset) ---------------------------------------------------------
    x0 = np.array([list(s.config.x0) for s in setups])
    batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    qpos[:, 0], qpos[:, 1] = x0[:, 1], x0[:, 0]
    qvel[:, 0], qvel[:, 1] = x0[:, 3], x0[:, 2]
    ctrl[:, 0] = x0[:, 3]
    batch.forward()

    # --- per-run constants --------------------------------------------------------------------
    vmax = _col(setups, lambda s: s.config.plant_params.velocity_limit)
    amax = _col(setups, lambda s: s.config.plant_params.acceleration_limit)
    period = ts
    fixed_full = np.array([s.config.mode == "full" for s in setups])
    mode = np.array([sc.initial_mode() for sc in schemes], dtype=np.int64)
    selector = stack([sc.selector for sc in schemes])
    l_nom = _col(setups, lambda s: s.config.design.physical.l)
    swing = _VectorLaw([sc.swingup for sc in schemes], l_nom)
    stab = _VectorLaw([sc.stabilizer for sc in schemes], l_nom)
    refs = [s.config.x_ref for s in setups]
    const_ref = all(len(r.times) == 1 for r in refs)
    ref = np.array([r.values[0] for r in refs])

    sens = [s.sensors for s in setups]
    sig_th = _col(setups, lambda s: s.sensors.noise_theta)
    sig_x = _col(setups, lambda s: s.sensors.noise_x)
    res_th = _col(setups, lambda s: s.sensors.resolution_theta)
    res_x = _col(setups, lambda s: s.sensors.resolution_x)
    q_th, q_x = res_th > 0, res_x > 0
    res_th_safe, res_x_safe = np.where(q_th, res_th, 1.0), np.where(q_x, res_x, 1.0)
    noisy = np.array([bool(s.noise_theta or s.noise_x) for s in sens])
    diff = np.array([s.differentiates for s in sens])
    alpha = np.array([lowpass_gain(s.velocity_filter_hz, ts) for s in sens])
    gens = [np.random.Generator(np.random.PCG64(s.seed)) if noisy[i] else None
            for i, s in enumerate(setups)]
    noise_idx = np.flatnonzero(noisy)
    blocks = np.zeros((B, NOISE_BLOCK, 2))

    dsteps = np.array([delay_steps(s.delay_s, ts) for s in setups], dtype=np.int64)
    any_delay = bool(dsteps.any())
    ring = int(dsteps.max()) + 1
    pipe = np.repeat(x0[:, 3:4], ring, axis=1)  # command issued at period k sits at k % ring
    rows = np.arange(B)
    kick_t = np.array([s.impulse.time if s.impulse else math.inf for s in setups])
    kick_dw = np.array([s.impulse.dtheta_dot if s.impulse else 0.0 for s in setups])
    kicked = ~np.isfinite(kick_t)

    # --- state of the loop ----------------------------------------------------------------------
    v_bar = np.clip(x0[:, 3], -vmax, vmax)
    prev_th = np.zeros(B)
    prev_x = np.zeros(B)
    w_est, u_est = x0[:, 2].copy(), x0[:, 3].copy()
    rec = np.empty((len(RECORDED), n + 1, B))

    any_quant = bool(q_th.any() or q_x.any())
    any_diff = bool(diff.any())

    def sense(m: int) -> ExplicitState:
        nonlocal prev_th, prev_x, w_est, u_est
        th, xc = qpos[:, 1].copy(), qpos[:, 0].copy()
        w, u = qvel[:, 1].copy(), qvel[:, 0].copy()
        if noise_idx.size:
            j = m % NOISE_BLOCK
            if j == 0:
                for i in noise_idx:
                    blocks[i] = gens[i].standard_normal((NOISE_BLOCK, 2))  # type: ignore[union-attr]
            th = np.where(noisy, th + sig_th * blocks[:, j, 0], th)
            xc = np.where(noisy, xc + sig_x * blocks[:, j, 1], xc)
        if any_quant:
            th = np.where(q_th, res_th_safe * np.floor(th / res_th_safe + 0.5), th)
            xc = np.where(q_x, res_x_safe * np.floor(xc / res_x_safe + 0.5), xc)
        if any_diff:
            if m == 0:
                we, ue = w.copy(), u.copy()
            else:
                we = w_est + alpha * ((th - prev_th) / ts - w_est)
                ue = u_est + alpha * ((xc - prev_x) / ts - u_est)
            prev_th, prev_x, w_est, u_est = th, xc, we, ue
            w = np.where(diff, we, w)
            u = np.where(diff, ue, u)
        return ExplicitState(th, xc, w, u)

    with np.errstate(all="ignore"):
        x = sense(0)
        for k in range(n):
            t = np.full(B, k * ts)  # time as k Ts, as MuJoCoPlant reports it
            if not const_ref:
                ref = np.array([r(tt) for r, tt in zip(refs, t, strict=True)])
            new_mode = selector(mode, x, ref)
            mode = np.where(fixed_full, new_mode, mode).astype(np.int64)
            v_sw, st_sw = swing(x, ref, B)
            v_st, st_st = stab(x, ref, B)
            is_stab = mode == MODE_STABILIZE
            v = np.where(is_stab, v_st, v_sw)
            status = np.where(is_stab, st_st, st_sw)
            # integrator with saturation (Integrator.step, vectorised)
            v, cmd, v_bar, sat = integrate_array(v_bar, v, period, vmax, amax)
            status = status | sat
            # actuation delay and impulses (DelayedPlant, KickedPlant)
            if any_delay:
                pipe[:, k % ring] = cmd
                sent = pipe[rows, (k - dsteps) % ring]
                sent = np.where(dsteps > 0, sent, cmd)
            else:
                sent = cmd
            if not kicked.all():
                due = ~kicked & (t >= kick_t)
                if due.any():
                    qvel[:, 1] = np.where(due, qvel[:, 1] + kick_dw, qvel[:, 1])
                    kicked = kicked | due
            ctrl[:, 0] = sent
            batch.step(nstep=substeps)
            r = rec[:, k, :]
            r[0], r[1], r[2], r[3], r[4] = t, x[0], x[1], x[2], x[3]
            r[5], r[6], r[7], r[8], r[9], r[10] = v, cmd, force[:, 0], mode, status, ref
            x = sense(k + 1)
        t = np.full(B, n * ts)
        if not const_ref:
            ref = np.array([r(tt) for r, tt in zip(refs, t, strict=True)])
        r = rec[:, n, :]
        r[0], r[1], r[2], r[3], r[4] = t, x[0], x[1], x[2], x[3]
        r[5], r[6], r[7], r[8], r[9], r[10] = math.nan, math.nan, math.nan, mode, 0, ref

    out = []
    for i, (s, sc) in enumerate(zip(setups, schemes, strict=True)):
        sc.mode = int(mode[i]) if mode[i] in (MODE_SWINGUP, MODE_STABILIZE) else MODE_SWINGUP
        cols = {name: np.ascontiguousarray(rec[j, :, i]) for j, name in enumerate(RECORDED)}
        cols = with_energies(cols, sc, s.config.design.physical, s.config.swingup.kc)
        out.append((Trajectory(cols, {"config": s.config.to_dict()}), sc))
    if not keep_models:
        del batch, models
    return out
