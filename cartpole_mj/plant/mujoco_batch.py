"""``B`` MuJoCo cart-poles stepped at once, as one :class:`~Plant` on ``(B,)`` arrays.

:class:`MuJoCoBatchPlant` is the batch counterpart of :class:`~cartpole_mj.plant.mujoco_plant.MuJoCoPlant`:
the same port (``reset``, ``step``, ``kick``, ``instability``), but every quantity is a ``(B,)`` array,
one entry per run. The one control loop (:func:`cartpole_mj.simulation.loop.run_loop`), the plant wrappers
(:mod:`cartpole_mj.plant.sensing`) and a stacked :class:`~cartpole_mj.blocks.scheme.ControlScheme` run on it
unchanged. :class:`mujoco.batch.Batch` (one model per run via per-simulation model fields, a
persistent thread pool) advances every simulation by ``Ts / timestep`` physics steps: bit-identical
to one ``mj_step`` loop per run (MuJoCo's guarantee for ``Batch``).

A run in which MuJoCo raises is frozen (not stepped again) and reported by :meth:`instability`; the
other runs go on.
"""

from __future__ import annotations

import ctypes
import functools
import threading
from dataclasses import fields
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco.batch import MODEL_FIELDS, Batch, SimulationError

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.stacking import stack
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.base import Measurement
from cartpole_mj.plant.health import instability_message
from cartpole_mj.plant.model import build_model, build_spec, structure
from cartpole_mj.plant.mujoco_plant import BAD_STATE_WARNINGS, MuJoCoPlant, substeps_for

__all__ = ["MuJoCoBatchPlant", "batch_from_params", "cached_model", "make_batch", "parameter_field",
           "parameter_values"]

_X, _TH = 0, 1  # qpos / qvel layout of models/cartpole.xml, as in mujoco_plant
_NUMBER = 1  # Batch.warning[sim, warning] holds (lastinfo, number) as MjData.warning does


@functools.lru_cache(maxsize=512)
def cached_model(params: PlantParams) -> mujoco.MjModel:
    """Compiled model of ``params`` (cached: repeats and controller grids share plants; read only)."""
    return build_model(params)


@functools.lru_cache(maxsize=16)
def indexed_model(params: PlantParams) -> mujoco.MjModel:
    """:func:`cached_model` of ``params`` with one ``userdata`` slot (the run's index for the compiled
    batch, :mod:`cartpole_mj.plant.mujoco_batch_compiled`): the same physics, field for field."""
    spec = build_spec(params)
    spec.nuserdata = 1
    return spec.compile()


def _field(m: mujoco.MjModel, name: str) -> np.ndarray:
    return np.asarray(getattr(m.opt, name[4:])) if name.startswith("opt.") else getattr(m, name)


_STRUCTURAL = ("inner_loop", "ki", "actuation_delay", "measurement_delay", "timestep")


def _representative(key: tuple[str, int, int]) -> PlantParams:
    """A plant of structure ``key`` (:func:`~cartpole_mj.plant.model.structure`) at the default timestep."""
    inner, n_act, n_meas = key
    ts = PlantParams().timestep
    return PlantParams(inner_loop=inner, ki=1.0 if inner == "pi" else 0.0,  # type: ignore[arg-type]
                       actuation_delay=n_act * ts, measurement_delay=n_meas * ts)


@functools.lru_cache(maxsize=16)
def _parameter_fields(key: tuple[str, int, int] = ("p", 0, 0)) -> tuple[str, ...]:
    """MjModel fields that :func:`build_model` changes when any :class:`PlantParams` value changes,
    among the models of one structure ``key``.

    Found once per structure by compiling one model and one with every value perturbed (the values
    that set the structure, and the timestep when a delay ties buffer sizes to it, stay).
    """
    base = _representative(key)
    a = build_model(base)
    perturbed = {f.name: getattr(base, f.name) * 1.1 + 0.01 for f in fields(PlantParams)
                 if f.name not in _STRUCTURAL}
    if base.inner_loop == "pi":
        perturbed["ki"] = base.ki * 1.1 + 0.01
    if key[1:] == (0, 0):
        perturbed["timestep"] = base.timestep * 0.5
    b = build_model(PlantParams(**{**{f.name: getattr(base, f.name) for f in fields(PlantParams)},
                                   **perturbed}))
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


class _Layout:
    """Where the parameter fields of one model structure lie: the fields in the model's buffer as one
    byte span ``[lo, hi)`` (offsets, dtypes and shapes inside it) and the ``opt.*`` fields apart."""

    def __init__(self, model: mujoco.MjModel, names: tuple[str, ...]) -> None:
        self.names = names
        arrays = {n: np.asarray(_field(model, n)) for n in names}
        self.opt = tuple(n for n in names if n.startswith("opt."))
        buf = [n for n in names if not n.startswith("opt.")]
        self.lo = min(arrays[n].ctypes.data for n in buf) if buf else 0
        self.hi = max(arrays[n].ctypes.data + arrays[n].nbytes for n in buf) if buf else 0
        self.at = {n: (arrays[n].ctypes.data - self.lo, arrays[n].nbytes, arrays[n].dtype, arrays[n].shape)
                   for n in buf}

    def read(self, model: mujoco.MjModel) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """The span's bytes (one copy) and copies of the ``opt.*`` fields of ``model``."""
        span = np.frombuffer((ctypes.c_char * (self.hi - self.lo)).from_address(self.lo), dtype=np.uint8)
        return span.copy(), tuple(np.array(_field(model, n)) for n in self.opt)


class _RawCompiler:
    """``mj_compile`` of an :class:`mujoco.MjSpec` straight into one scratch :class:`mujoco.MjModel`
    per model structure, through MuJoCo's C API (``ctypes``; ``mj_copyModel`` into the scratch, which
    needs every size equal, checked): the same compilation as ``spec.compile()``, without building a
    Python ``MjModel`` (its wrapper and the numpy views of every field cost about three times the
    compilation itself: 0.9 ms against 0.25 ms a model on the default cart-pole). Thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._scratch: dict[tuple[str, int, int], tuple[mujoco.MjModel, _Layout]] = {}
        self._lib: ctypes.CDLL | None = None
        self._failed = False

    def _load(self) -> ctypes.CDLL | None:
        if self._lib is None and not self._failed:
            try:  # the library the bindings loaded (dlopen of the same file returns that handle)
                path = next(iter(sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))))
                lib = ctypes.CDLL(str(path))
                lib.mj_compile.restype = ctypes.c_void_p
                lib.mj_compile.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
                lib.mj_copyModel.restype = ctypes.c_void_p
                lib.mj_copyModel.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
                lib.mj_deleteModel.argtypes = [ctypes.c_void_p]
                self._lib = lib
            except (StopIteration, OSError, AttributeError):  # pragma: no cover - another build
                self._failed = True
        return self._lib

    def values(self, params: PlantParams, key: tuple[str, int, int], names: tuple[str, ...]
               ) -> tuple[_Layout, np.ndarray, tuple[np.ndarray, ...]]:
        """The parameter fields ``names`` of ``build_model(params)`` (``params`` of structure ``key``):
        their layout, the bytes of their span and the ``opt.*`` values (copies)."""
        lib = self._load()
        spec = build_spec(params)
        with self._lock:
            held = self._scratch.get(key)
            raw = lib.mj_compile(spec._address, None) if lib is not None and held is not None else None
            if raw:
                scratch, layout = held  # type: ignore[misc]
                try:
                    if _same_sizes(raw, scratch):
                        lib.mj_copyModel(scratch._address, raw)  # type: ignore[union-attr]
                        return (layout, *layout.read(scratch))
                finally:
                    lib.mj_deleteModel(raw)  # type: ignore[union-attr]
            # the first model of a structure, another size, or a compile error (raised here, as always)
            model = spec.compile()
            layout = _Layout(model, names)
            if lib is not None and key not in self._scratch:
                self._scratch[key] = (model, layout)
            return (layout, *layout.read(model))


_RAW = _RawCompiler()


def _same_sizes(raw: int, model: mujoco.MjModel) -> bool:
    """Whether the ``mjModel*`` at ``raw`` has every size of ``model`` (the struct opens with its
    ``int64`` sizes, ``nbuffer`` last: ``MjModel._sizes``)."""
    sizes = np.asarray(getattr(model, "_sizes", ()))
    if sizes.dtype != np.int64 or not sizes.size or sizes[-1] != model.nbuffer:  # pragma: no cover
        return False  # bindings of another layout: spec.compile() instead
    head = np.frombuffer((ctypes.c_int64 * sizes.size).from_address(raw), dtype=np.int64)
    return bool(np.array_equal(head, sizes))


@functools.lru_cache(maxsize=4096)
def parameter_values(params: PlantParams) -> tuple[Any, np.ndarray, tuple[np.ndarray, ...]]:
    """The :func:`_parameter_fields` of ``build_model(params)`` (its structure's), bit for bit, as
    ``(layout, span bytes, opt values)`` (:func:`parameter_field`): ``params`` go into the model
    through :func:`~cartpole_mj.plant.model.build_spec` and MuJoCo's compiler, as for every model, but
    no Python ``MjModel`` is built per plant (:class:`_RawCompiler`; cached: repeats and controller
    grids share plants; read only)."""
    key = structure(params)
    return _RAW.values(params, key, _parameter_fields(key))


def parameter_field(params: PlantParams, name: str) -> np.ndarray:
    """One field of :func:`parameter_values` as an array (a view of the cached bytes: read only)."""
    layout, span, opt = parameter_values(params)
    if name in layout.opt:
        return opt[layout.opt.index(name)]
    off, nbytes, dtype, shape = layout.at[name]
    return span[off:off + nbytes].view(dtype).reshape(shape)


def batch_from_params(params: list[PlantParams], nthread: int = 1, base: mujoco.MjModel | None = None
                      ) -> Batch:
    """:func:`make_batch` of ``[cached_model(p) for p in params]``, the same batch field for field
    (a field whose bytes differ between runs gets per-run values), from :func:`parameter_values`:
    no ``MjModel`` per run, every field of every run copied at once."""
    batch = Batch(cached_model(params[0]) if base is None else base, nsim=len(params), nthread=nthread)
    per_run = [parameter_values(p) for p in params]
    layout = per_run[0][0]
    if any(v[0] is not layout for v in per_run):  # pragma: no cover - the scratch was replaced
        return make_batch([cached_model(p) for p in params], nthread, structure(params[0]), base)
    spans = np.stack([v[1] for v in per_run])  # (B, bytes)
    for name in layout.names:
        if name in layout.opt:
            j = layout.opt.index(name)
            values = np.stack([v[2][j] for v in per_run])
        else:
            off, nbytes, dtype, shape = layout.at[name]
            raw = spans[:, off:off + nbytes]
            if (raw == raw[:1]).all():
                continue
            values = np.ascontiguousarray(raw).view(dtype).reshape(len(params), *shape)
        if (values == values[:1]).all() and not np.isnan(values).any():
            continue
        batch.expand(name)[...] = values
    return batch


def make_batch(models: list[mujoco.MjModel], nthread: int = 1,
               key: tuple[str, int, int] = ("p", 0, 0), base: mujoco.MjModel | None = None) -> Batch:
    """A :class:`mujoco.batch.Batch` running simulation ``i`` on ``models[i]``.

    The models come from one MJCF with different parameters: the fields that differ are given
    per-simulation values copied from the compiled models (``Batch.expand``), which keeps one shared
    model in cache and is bit-identical to stepping each compiled model on its own. ``base`` (default
    ``models[0]``): the batch's shared model, ``models[0]`` with other sizes that the physics does not
    read (:func:`indexed_model`).
    """
    batch = Batch(models[0] if base is None else base, nsim=len(models), nthread=nthread)
    for name in _parameter_fields(key):
        ref = np.asarray(_field(models[0], name))
        values = [np.asarray(_field(m, name)) for m in models]
        if all(np.array_equal(ref, v) for v in values[1:]):
            continue
        arr = batch.expand(name)
        for i, v in enumerate(values):
            arr[i] = v
    return batch


class MuJoCoBatchPlant:
    """``len(params)`` MuJoCo cart-poles as one plant over ``(B,)`` arrays (see module docstring).

    Parameters
    ----------
    params : list of PlantParams
        One plant per run; all must have the same physics timestep.
    control_period : float
        ``Ts`` [s], a whole multiple of the timestep.
    nthread : int
        Threads of the batch (1: step in this thread).
    """

    def __init__(self, params: list[PlantParams], control_period: float, nthread: int = 1) -> None:
        if not params:
            raise ValueError("a batch plant needs at least one run")
        steps = {substeps_for(control_period, p.timestep) for p in params}
        if len(steps) != 1:
            raise ValueError(f"runs of one batch need the same substeps per period, got {sorted(steps)}")
        keys = {structure(p) for p in params}
        if len(keys) != 1:
            raise ValueError("runs of one batch need the same inner_loop, actuation_delay and "
                             f"measurement_delay (in timesteps), got {sorted(keys)}")
        self.params = list(params)
        self.batch_size = len(params)
        self.control_period = control_period
        (self.substeps,) = steps
        (self._key,) = keys
        # a plain batch gets the run-index slot of the compiled batch (mujoco_batch_compiled)
        base = indexed_model(params[0]) if self._key == ("p", 0, 0) else None
        self.batch = batch_from_params(self.params, nthread, base)
        self.limits = stack([CommandLimits(p.velocity_limit, p.acceleration_limit) for p in params])
        b = self.batch
        self._qpos, self._qvel = b.bind("qpos"), b.bind("qvel")
        self._ctrl, self._force = b.bind("ctrl"), b.bind("actuator_force")
        self._track = np.array([p.track_half_length for p in params])
        self._errors: list[str | None] = [None] * self.batch_size
        self._alive: np.ndarray = np.ones(self.batch_size, dtype=bool)
        self._ids: np.ndarray | None = None
        self._extreme = np.zeros(self.batch_size)
        self._k = 0
        inner, n_act, n_meas = self._key
        self._pi = inner == "pi"
        self._delayed = bool(n_meas)
        self._history = bool(n_act or n_meas)
        if self._pi:
            self._act, self._force = b.bind("act"), b.bind("qfrc_actuator")
            self._windup = np.array([p.force_limit / p.ki for p in params])
        if self._delayed:
            self._sensed = b.bind("sensordata")
        # the loop records the true state where the measurement is not it (simulation/loop.py)
        self.true_state = self._true_state if self._delayed else None
        if self._history:
            self._hist = b.bind("history")

    def _true_state(self) -> ExplicitState:
        """The simulated state of every run now (the delayed sensors report an older one)."""
        q, w = self._qpos, self._qvel
        return ExplicitState(q[:, _TH].copy(), q[:, _X].copy(), w[:, _TH].copy(), w[:, _X].copy())

    def _measure(self) -> Measurement:
        if self._delayed:  # the sensors' (delayed) reading
            s = self._sensed
            x_c = s[:, 1].copy()
            np.maximum(self._extreme, np.abs(self._qpos[:, _X]), out=self._extreme)
            return Measurement(np.full(self.batch_size, self._k * self.control_period),
                               ExplicitState(s[:, 0].copy(), x_c, s[:, 2].copy(), s[:, 3].copy()),
                               s[:, 4].copy())
        q, w = self._qpos, self._qvel
        x_c = q[:, _X].copy()
        np.maximum(self._extreme, np.abs(x_c), out=self._extreme)  # NaN propagates: sticky
        return Measurement(np.full(self.batch_size, self._k * self.control_period),
                           ExplicitState(q[:, _TH].copy(), x_c, w[:, _TH].copy(), w[:, _X].copy()),
                           self._force[:, 0].copy())

    def reset(self, x0: ExplicitState) -> Measurement:
        """Put every run in its state ``x0`` (``(B,)`` arrays) at ``t = 0`` and measure."""
        b = self.batch
        b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        q, w = self._qpos, self._qvel
        q[:, _X], q[:, _TH] = x0.x_c, x0.theta
        w[:, _X], w[:, _TH] = x0.x_c_dot, x0.theta_dot
        self._ctrl[:] = np.asarray(x0.x_c_dot, dtype=float).reshape(-1, 1)
        if self._pi:
            self._act[:, 0] = x0.x_c
        if self._history:  # the delay buffers hold the initial command and state, per run
            self._init_delays(x0)
        self._errors = [None] * self.batch_size
        self._alive[:] = True
        self._ids = None
        self._k = 0
        self._extreme = np.abs(np.asarray(x0.x_c, dtype=float)) * np.ones(self.batch_size)
        self._call(b.forward)  # delayed sensors read the initial state from the filled buffers
        return self._measure()

    def _init_delays(self, x0: ExplicitState) -> None:
        """Fill each run's delay buffers as :meth:`MuJoCoPlant.reset` does (one scratch plant per run)."""
        cols = [np.broadcast_to(np.asarray(c, dtype=float), (self.batch_size,)) for c in x0]
        for i, p in enumerate(self.params):
            one = MuJoCoPlant(p, self.control_period, model=cached_model(p))
            one.reset(ExplicitState(*(float(c[i]) for c in cols)))
            self._hist[i] = one.data.history

    def _call(self, fn: Any, **kwargs: Any) -> None:
        try:
            fn(ids=self._ids, **kwargs)
        except SimulationError as exc:  # those runs keep their state; freeze them, go on with the rest
            for i in np.asarray(exc.ids).tolist():
                self._errors[i] = self.batch.error(i) or str(exc)
                self._alive[i] = False
            self._ids = np.flatnonzero(self._alive)

    def step(self, v_bar: np.ndarray, v: np.ndarray) -> Measurement:
        """Hold each run's command ``v_bar`` for one period (``v`` is unused: a real velocity loop)."""
        if self._ctrl.shape[1] == 1:
            self._ctrl[:, 0] = v_bar
        else:
            self._ctrl[:] = np.asarray(v_bar, dtype=float).reshape(-1, 1)
        if self._ids is None or self._ids.size:
            self._call(self.batch.step, nstep=self.substeps)
        self._k += 1
        if self._pi:  # anti-windup, as MuJoCoPlant: |act - x_c| <= force_limit / ki
            x_c = self._qpos[:, _X]
            np.clip(self._act[:, 0], x_c - self._windup, x_c + self._windup, out=self._act[:, 0])
        return self._measure()

    def kick(self, dtheta_dot: np.ndarray) -> None:
        """Add ``dtheta_dot`` (per run) to each pendulum's angular velocity."""
        self._qvel[:, _TH] += dtheta_dot

    def instability(self) -> list[str | None]:
        """Per run: why it is invalid (:func:`~cartpole_mj.plant.health.instability_message`), or None."""
        w = self.batch.warning
        out = []
        for i in range(self.batch_size):
            counts = {label: int(w[i, int(code), _NUMBER]) for label, code in BAD_STATE_WARNINGS.items()}
            out.append(instability_message(counts, float(self._extreme[i]), float(self._track[i]),
                                           self._errors[i]))
        return out

    def close(self) -> None:
        """Nothing to release (the batch's threads end with it)."""
