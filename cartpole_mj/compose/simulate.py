"""``simulate()``: one run of a control scheme on a plant, the library call behind ``cartpole-mj run``."""

from __future__ import annotations

import copy
import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any

import numpy as np

from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.compose import laws  # noqa: F401 - registers the laws that need composition
from cartpole_mj.compose.registry import (
    DEFAULT_SWINGUP_LAW,
    SCHEMES,
    STABILIZERS,
    SWINGUP_LAW_PER_RUN,
    DesignSpec,
    check_swingup_law,
)
from cartpole_mj.core._math import wrap_angle
from cartpole_mj.core.coords import THESIS_X0, ExplicitState
from cartpole_mj.core.energy import mechanical_energy, new_energy
from cartpole_mj.core.params import (
    ParameterError,
    Physical,
    PlantParams,
    SelectorThresholds,
    SwingUpGains,
    nominal_design_plant,
)
from cartpole_mj.core.reference import Schedule
from cartpole_mj.core.stopsignals import deferred
from cartpole_mj.design.errors import DesignError
from cartpole_mj.design.swingup import check_swingup
from cartpole_mj.plant.base import Plant
from cartpole_mj.schema import MAX_DURATION, PLANT_KINDS, check_run  # noqa: F401 - MAX_DURATION re-exported
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.metrics import MetricsAccumulator, MetricsSink, batch_run_metrics, run_metrics
from cartpole_mj.simulation.trajectory import RECORDED, Recorder, Trajectory

__all__ = [
    "DESIGN_SOURCES",
    "PLANTS",
    "THESIS_X0",
    "RunConfig",
    "RunResult",
    "SimulationError",
    "batch_key",
    "bind_stream",
    "check_design",
    "design_plant",
    "finish_run",
    "make_plant",
    "resolve_design_source",
    "simulate",
    "simulate_batch",
]


class SimulationError(RuntimeError):
    """The plant became numerically invalid during a run (not an input error)."""

PLANTS = PLANT_KINDS
DESIGN_SOURCES = ("plant", "nominal")
"""Design sources of :attr:`RunConfig.design_source` (``--design``, ``design = "..."``)."""


def resolve_design_source(design: str | None, nominal_given: bool) -> str:
    """The one rule of the default design source, for a run, a sweep row and a command: ``design`` as
    given, else ``"nominal"`` when a nominal pendulum is given, else ``"plant"`` (validated by
    :class:`RunConfig`)."""
    if design is None:
        return "nominal" if nominal_given else "plant"
    return design


@dataclass(frozen=True)
class RunConfig:
    """Everything one run needs. Defaults: the thesis's full explicit scheme (Fig. 4.13-4.14) on MuJoCo.

    ``nominal`` is the pendulum the controllers are designed for; by default it is the plant's own
    ``(l, g, r1)`` (no model mismatch). Give it to study mismatch: the plant changes, the gains do not.
    """

    scheme: str = "explicit"
    stabilizer: str | None = None
    mode: str = "full"
    plant: str = "mujoco"
    plant_params: PlantParams = field(default_factory=PlantParams)
    nominal: Physical | None = None
    swingup: SwingUpGains = field(default_factory=SwingUpGains)
    selector: SelectorThresholds = field(default_factory=SelectorThresholds)
    Q: tuple[float, float, float, float] = (1.0, 60.0, 1.0, 12.0)
    R: float = 1.0
    x0: ExplicitState = THESIS_X0
    duration: float = 30.0
    control_period: float = 0.001
    x_ref: Schedule = field(default_factory=Schedule)
    robust: bool = False
    """The robust preset (:mod:`cartpole_mj.compose.robust`): basin selector + adaptive-target swing-up."""
    swingup_law: str = DEFAULT_SWINGUP_LAW
    """Swing-up law by name (:data:`cartpole_mj.compose.registry.SWINGUP_LAWS`; ``--swingup``, key
    ``swingup``).
    ``thesis``: the scheme's law with the gains ``swingup``; any other law hands over through the
    basin selector (:func:`cartpole_mj.compose.robust.build_swingup_scheme`)."""

    design_source: str | None = None
    """Where the gains, the basin and the swing-up plan are designed (``--design``, key ``design``):
    ``"plant"``, on the run's own plant (``plant_params.nominal()``, its limits, track and, for the
    ``optimal`` law, its MuJoCo model); ``"nominal"``, on the nominal pendulum ``nominal`` (default: the
    thesis's, :meth:`PlantParams.nominal` of the default plant) with the run's limits and track, so the
    plant may differ from what the controllers assume. None: ``"nominal"`` when ``nominal`` is given,
    else ``"plant"`` (the documented default of every entry point). Resolved at construction, stored in
    the metrics (``design``) and in every sweep row."""

    def __post_init__(self) -> None:
        # as given, before the design source is resolved (with_() starts from these)
        object.__setattr__(self, "_given_design", (self.design_source, self.nominal))
        src = resolve_design_source(self.design_source, self.nominal is not None)
        if src not in DESIGN_SOURCES:
            raise ParameterError("design", f"must be one of {', '.join(DESIGN_SOURCES)}, got {src!r}")
        if src == "plant" and self.nominal is not None:
            raise ParameterError("design", "a nominal pendulum is given, so the design is on nominal "
                                 "parameters: use design = 'nominal' or drop the nominal pendulum")
        if src == "nominal" and self.nominal is None:
            object.__setattr__(self, "nominal", PlantParams().nominal())
        object.__setattr__(self, "design_source", src)
        if not isinstance(self.robust, bool):
            raise ParameterError("robust", f"must be true or false, got {self.robust!r}")
        check_swingup_law(self.swingup_law)
        # every rule (ranges, names, control period vs timestep, duration vs period, x0 inside the
        # limits, reference inside the track) is in cartpole_mj.schema, written once
        x0, q = check_run(self, SCHEMES, STABILIZERS, Schedule)
        object.__setattr__(self, "x0", ExplicitState(*x0))
        object.__setattr__(self, "Q", q)

    @property
    def design(self) -> DesignSpec:
        """Nominal pendulum and weights the gains are designed for."""
        return DesignSpec(self.nominal or self.plant_params.nominal(), self.Q, self.R)

    def with_(self, **changes: Any) -> RunConfig:
        """A copy with ``changes`` applied (validated again).

        A change of ``design_source`` or ``nominal`` starts from the values as given, not as resolved:
        ``RunConfig(design_source="nominal").with_(design_source="plant")`` drops the thesis pendulum
        it had filled in, ``RunConfig().with_(nominal=...)`` becomes a nominal design.
        """
        if "design_source" in changes or "nominal" in changes:
            src, nominal = getattr(self, "_given_design", (self.design_source, self.nominal))
            changes = {"design_source": src, "nominal": nominal, **changes}
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (stored in trajectory metadata).

        Equal to ``dataclasses.asdict(self)`` with ``x_ref`` as text, ``x0`` as a list and ``nominal``
        the design's pendulum, built without asdict's deep copies of the fields it replaces (a batch
        builds one per run)."""
        out = {f.name: None if f.name in _REPLACED else _as_plain(getattr(self, f.name))
               for f in _config_fields()}
        out["x_ref"] = str(self.x_ref)
        out["x0"] = list(self.x0)
        out["nominal"] = _as_plain(self.design.physical)
        return out


_REPLACED = frozenset({"x_ref", "x0", "nominal"})
_ATOMIC = (float, int, str, bool, type(None))


@functools.cache
def _class_fields(cls: type) -> tuple[Any, ...]:
    return fields(cls)


def _config_fields() -> tuple[Any, ...]:
    return _class_fields(RunConfig)


def _as_plain(value: Any) -> Any:
    """``dataclasses.asdict``'s conversion of one value (dataclasses to dicts, containers rebuilt,
    other values deep-copied; atomic values are their own copies)."""
    if type(value) in _ATOMIC:
        return value
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _as_plain(getattr(value, f.name)) for f in _class_fields(type(value))}
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return type(value)(*[_as_plain(v) for v in value])
    if isinstance(value, list | tuple):
        return type(value)(_as_plain(v) for v in value)
    if isinstance(value, dict):
        return type(value)((_as_plain(k), _as_plain(v)) for k, v in value.items())
    return copy.deepcopy(value)


@dataclass
class RunResult:
    """Trajectory, metrics and the scheme object that produced them."""

    trajectory: Trajectory
    metrics: dict[str, Any]
    scheme: ControlScheme


def make_plant(config: RunConfig) -> Plant:
    """The plant object ``config.plant`` names."""
    if config.plant == "mujoco":
        from cartpole_mj.plant.mujoco_plant import MuJoCoPlant

        return MuJoCoPlant(config.plant_params, config.control_period)
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.plant.snf import SNFPlant

    p = config.plant_params
    return SNFPlant(p.nominal(), config.control_period, substeps=4,
                    limits=CommandLimits(p.velocity_limit, p.acceleration_limit),
                    track_half_length=p.track_half_length)


def make_scheme(config: RunConfig, plant: Plant | None = None) -> ControlScheme:
    """The scheme of ``config`` with the plant's command limits (default: those of ``config``'s plant);
    the robust preset also designs its state estimate for the plant's sensors (``plant.sensors``,
    a :class:`~cartpole_mj.plant.sensing.SensedPlant`'s) and its gate and swing-up for the MuJoCo
    plant's drive (force limit, moved mass, rail friction, loop, delays: the limits the design check
    reads; :func:`cartpole_mj.compose.robust.drive_design`)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.robust import build_swingup_scheme

    p = config.plant_params
    limits = plant.limits if plant is not None else CommandLimits(p.velocity_limit, p.acceleration_limit)
    sensors = getattr(plant, "sensors", None) if plant is not None else None
    return build_swingup_scheme(config.swingup_law, config.scheme, config.stabilizer, config.swingup,
                                config.selector, config.design, config.control_period, limits,
                                config.mode, config.robust, config.x0, design_plant(config),
                                design_source=config.design_source,
                                sensors=sensors if not isinstance(sensors, list | tuple) else None,
                                drive=config.plant_params if config.plant == "mujoco" else None)


def design_plant(config: RunConfig) -> PlantParams:
    """The nominal project plant a swing-up law's design may use (:class:`SwingUpContext` ``plant``).

    Without a declared ``nominal`` the plant *is* the design's (no mismatch): its parameters. With one
    (a mismatch study, every sweep scenario), the design must not see the true plant: the default
    plant with the nominal pendulum, the run's limits and its track (geometry the user knows).
    """
    p = config.plant_params
    if config.nominal is None:
        return p
    return nominal_design_plant(config.nominal, p.velocity_limit, p.acceleration_limit,
                                p.track_half_length, p.timestep)


def with_energies(columns: dict[str, np.ndarray], scheme: ControlScheme,
                  physical: Physical, kc: float) -> dict[str, np.ndarray]:
    """Add ``theta_wrapped``, ``E`` (4.4), ``Ebar`` (4.5), ``U`` (4.7) and ``Hd`` (nominal l, g)."""
    x = ExplicitState(columns["theta"], columns["x_c"], columns["theta_dot"], columns["x_c_dot"])
    cols = dict(columns)
    cols["theta_wrapped"] = wrap_angle(x.theta)
    cols["E"] = mechanical_energy(x.theta, x.theta_dot, x.x_c_dot, physical.l, physical.g)
    cols["Ebar"] = new_energy(x.theta, x.theta_dot, x.x_c_dot, physical.l, physical.g, kc)
    cols["U"], cols["Hd"] = (np.asarray(a, dtype=float) for a in scheme.storages(x, columns["x_c_ref"]))
    return cols


_ENERGY_BLOCK = 16
"""Runs per block of :func:`batch_energies`."""

DERIVED_COLUMNS = ("theta_wrapped", "E", "Ebar", "U", "Hd")
"""The columns :func:`with_energies` adds, in its order."""


def batch_energies(columns: dict[str, np.ndarray], schemes: Sequence[ControlScheme],
                   configs: Sequence[RunConfig], block: int = _ENERGY_BLOCK
                   ) -> list[dict[str, np.ndarray] | None]:
    """:func:`with_energies`'s columns of every run of a batch, a block of runs at a time.

    ``columns`` are the batch's recorded ``(B, T)`` arrays (row ``j``: run ``j``), ``schemes`` and
    ``configs`` each run's. Per run, its :data:`DERIVED_COLUMNS` as rows of ``(block, T)`` arrays,
    equal bit for bit to :func:`with_energies` of that run's columns: the same expressions
    (:func:`~cartpole_mj.core._math.wrap_angle`, (4.4), (4.5), each law's ``storage``) on the same
    ufuncs, evaluated once per block on ``(block, T)`` arrays with the runs' differing constants as
    ``(block, 1)`` columns (:func:`~cartpole_mj.blocks.stacking.stack` with ``column=True``), instead
    of ~40 numpy calls per run (``tests/compose/test_batch_energies.py``). None for the runs of a
    block that cannot be evaluated so (a non-finite state, laws that do not stack, a storage that is
    not one value per row): the caller computes those per run (:func:`with_energies`), as before.
    Small blocks keep the temporaries in memory the allocator reuses (whole-batch temporaries are
    fresh memory, whose first touch costs more than the per-run arithmetic:
    ``experiments/bench_batch_memory.py``).
    """
    t = np.asarray(columns["t"])
    b_all = t.shape[0]
    out: list[dict[str, np.ndarray] | None] = [None] * b_all
    for i in range(0, b_all, block):
        rows = slice(i, min(b_all, i + block))
        got = _block_energies({k: np.ascontiguousarray(np.asarray(columns[k])[rows])
                               for k in _ENERGY_INPUTS}, schemes[rows], configs[rows])
        if got is None:
            continue
        for j in range(rows.stop - rows.start):
            out[i + j] = {k: got[k][j] for k in DERIVED_COLUMNS}
    return out


_ENERGY_INPUTS = ("theta", "x_c", "theta_dot", "x_c_dot", "x_c_ref")


def _param_column(values: list[float]) -> Any:
    """One float if every run has the same (as :func:`with_energies` gets it), else a ``(b, 1)`` column."""
    first = values[0]
    return first if all(v == first for v in values) else np.array(values, dtype=float)[:, None]


def _stacked_map(maps: list[Any]) -> tuple[bool, Any]:
    """``(ok, map)``: the runs' coordinate maps as one map over ``(b, T)`` arrays (None: identity)."""
    if all(m is None for m in maps):
        return True, None
    first = maps[0]
    if not all(isinstance(m, functools.partial) and m.func is first.func and not m.args
               and set(m.keywords) == {"l"} for m in maps):
        return False, None
    return True, functools.partial(first.func, l=_param_column([float(m.keywords["l"]) for m in maps]))


def _compiled_derived(cols: dict[str, np.ndarray], schemes: Sequence[ControlScheme],
                      configs: Sequence[RunConfig]) -> tuple[np.ndarray, tuple[bool, bool]] | None:
    """The block's derived columns in one compiled pass
    (:func:`~cartpole_mj.blocks.compiled_energies.derived_columns`: ``theta_wrapped``, ``E``, ``Ebar``
    always, ``U`` / ``Hd`` where every run's law is compiled there, as the flags say), or None (numba
    missing or ``CARTPOLE_MJ_COMPILED=0``: the numpy block path)."""
    import os

    if os.environ.get("CARTPOLE_MJ_COMPILED", "").strip() == "0":
        return None
    try:
        import numba  # noqa: F401

        from cartpole_mj.blocks import compiled_energies as ce
    except ImportError:  # pragma: no cover - numba missing
        return None
    energy = np.empty((len(configs), 4))
    codes = np.zeros((2, len(configs)), dtype=np.int64)
    consts = np.zeros((2, len(configs), ce.WIDTH))
    for j, (sc, c) in enumerate(zip(schemes, configs, strict=True)):
        p = c.design.physical
        energy[j] = (p.l * p.l, 2.0 * p.l, p.g * p.l, c.swingup.kc)
        for mode, pack in enumerate((ce.pack_swingup_storage, ce.pack_stabilizer_storage)):
            if sc._maps[mode] is None:
                codes[mode, j], consts[mode, j] = pack(sc._laws[mode])
    out = ce.derived_columns(cols, energy, codes[0], consts[0], codes[1], consts[1])
    return out, (bool(codes[0].all()), bool(codes[1].all()))


def _block_energies(cols: dict[str, np.ndarray], schemes: Sequence[ControlScheme],
                    configs: Sequence[RunConfig]) -> dict[str, np.ndarray] | None:
    """:func:`batch_energies` of one block (None: compute these runs per run)."""
    from cartpole_mj.blocks.stacking import UnstackableError, stack

    shape = cols["theta"].shape
    if not all(np.isfinite(cols[c]).all() for c in _STATE_COLUMNS):
        return None  # an invalid run is rejected before its energies (_result)
    x = ExplicitState(cols["theta"], cols["x_c"], cols["theta_dot"], cols["x_c_dot"])
    ph = [c.design.physical for c in configs]
    fast = _compiled_derived(cols, schemes, configs)
    storages: list[np.ndarray] = []
    for mode in range(2):
        if fast is not None and fast[1][mode]:
            storages.append(fast[0][3 + mode])
            continue
        try:
            ok, cmap = _stacked_map([sc._maps[mode] for sc in schemes])
            if not ok:
                raise UnstackableError("coordinate maps")
            law = stack([sc._laws[mode] for sc in schemes], column=True)
            got = np.asarray(law.storage(x if cmap is None else cmap(x), cols["x_c_ref"]), dtype=float)
        except (UnstackableError, TypeError, ValueError, AttributeError):
            got = None  # laws that do not stack (state of their own): each run's law on its row
        if got is None or got.shape != shape:
            got = np.empty(shape)
            for j, sc in enumerate(schemes):
                xj = ExplicitState(*(c[j] for c in x))
                cm = sc._maps[mode]
                row = np.asarray(sc._laws[mode].storage(xj if cm is None else cm(xj), cols["x_c_ref"][j]),
                                 dtype=float)
                if row.shape != shape[1:]:
                    return None  # not one value per row (as with_energies would keep it): per run
                got[j] = row
        storages.append(got)
    if fast is not None:
        return {"theta_wrapped": fast[0][0], "E": fast[0][1], "Ebar": fast[0][2],
                "U": storages[0], "Hd": storages[1]}
    l, g = _param_column([p.l for p in ph]), _param_column([p.g for p in ph])
    kc = _param_column([c.swingup.kc for c in configs])
    return {"theta_wrapped": wrap_angle(x.theta),
            "E": mechanical_energy(x.theta, x.theta_dot, x.x_c_dot, l, g),
            "Ebar": new_energy(x.theta, x.theta_dot, x.x_c_dot, l, g, kc),
            "U": storages[0], "Hd": storages[1]}


def check_design(config: RunConfig) -> None:
    """Conditions of the run that the design states (raise :class:`~cartpole_mj.design.errors.DesignError`).

    Assumption 4.1: the swing-up cannot leave the hanging rest (``Ebar = -2 g l`` with zero rates), so
    a run whose swing-up is active must not start there; also checks (4.11) for the gains. Every
    engine calls this before a run (:func:`simulate`, :func:`simulate_batch`). The robust preset
    (:mod:`cartpole_mj.compose.robust`) leaves the hanging rest with a bounded excitation and checks its own
    adapted targets; a swing-up law other than ``thesis`` has its own design (its factory).
    """
    if config.mode != "stabilizer" and not config.robust and config.swingup_law == DEFAULT_SWINGUP_LAW:
        ph = config.design.physical
        x0 = config.x0
        check_swingup(config.swingup, ph, x0_energy=float(
            new_energy(x0.theta, x0.theta_dot, x0.x_c_dot, ph.l, ph.g, config.swingup.kc)))


def _design_check_metrics(config: RunConfig, sensors: Any = None) -> dict[str, Any]:
    """``design_check`` (``ok`` / ``warning`` / ``infeasible``) and ``design_check_reason`` of the run's
    plant (:func:`cartpole_mj.compose.design_check.design_check`; ``sensors``: the plant's), for its
    metrics."""
    from cartpole_mj.compose.design_check import design_check

    if isinstance(sensors, list | tuple):
        sensors = None
    verdict = design_check(config, design_plant(config), sensors=sensors)
    return {"design_check": verdict.level, "design_check_reason": verdict.reason}


def bind_stream(config: RunConfig, scheme: ControlScheme, stream: Any) -> None:
    """Prepare a streaming sink (:class:`~cartpole_mj.simulation.trajectory.ParquetTrajectoryWriter`,
    :class:`~cartpole_mj.simulation.metrics.MetricsSink`) for a run of ``config``: each block gets the
    derived columns (:func:`with_energies`) and the metrics know the track and the period."""
    stream.bind(lambda cols: with_energies(cols, scheme, config.design.physical, config.swingup.kc))
    if hasattr(stream, "accumulator"):  # the end-stop metrics need the track and the period
        stream.accumulator = MetricsAccumulator(config.plant_params.track_half_length, config.control_period)


def finish_run(config: RunConfig, scheme: ControlScheme, rec: Recorder, wall: float,
               extra: dict[str, Any] | None = None, why_invalid: str | None = None,
               strict: bool = True) -> RunResult:
    """The one path from a finished loop to a :class:`RunResult` (``simulate``, ``simulate_batch`` per
    run, the rig session): the rows (kept, or streamed to ``rec.sink``) become the trajectory with its
    energies, the metrics (:func:`~cartpole_mj.simulation.metrics.run_metrics`, streamed or whole),
    ``wall_time_s``, the design source ``design`` and ``extra`` (safety, real-time statistics, the stop
    reason).

    ``strict`` (simulation): a plant that became invalid (``why_invalid``, the plant's health check) or
    a non-finite state raises :class:`SimulationError` (a sweep records it as a failed row). The rig
    passes ``strict=False``: what the rig measured is the record of a real run, kept whatever it holds.
    """
    extra = {"wall_time_s": wall, "design": config.design_source, **(extra or {})}
    meta = {"config": config.to_dict(), "wall_time_s": wall}
    stream = rec.sink if not rec.keep else None
    if stream is not None:  # the rows went to the writer as they came: metrics from it, none kept
        if strict and why_invalid is not None:
            raise SimulationError(why_invalid)
        rec.flush()
        if strict and getattr(stream, "nonfinite", False):
            raise SimulationError("the state became non-finite: the run is invalid")
        metrics = stream.finish(meta, extra)
        return RunResult(Trajectory({}, stream.meta), metrics, scheme)
    return _result(config, rec.columns(), scheme, wall, why_invalid, extra, strict)


def _result(config: RunConfig, columns: dict[str, np.ndarray], scheme: ControlScheme, wall: float,
            why_invalid: str | None, extra: dict[str, Any] | None = None, strict: bool = True,
            metrics: dict[str, Any] | None = None,
            energies: dict[str, np.ndarray] | None = None) -> RunResult:
    """Trajectory and metrics of one finished run from its kept rows (:func:`finish_run`); raises
    :class:`SimulationError` if it is invalid (``strict``). ``metrics``: the run's
    :func:`~cartpole_mj.simulation.metrics.run_metrics` computed already (a batch computes them for
    all its runs at once, :func:`~cartpole_mj.simulation.metrics.batch_run_metrics`); ``energies``:
    its :func:`with_energies` columns computed already (:func:`batch_energies`)."""
    if strict:
        if why_invalid is None and not all(np.isfinite(columns[c]).all() for c in _STATE_COLUMNS):
            why_invalid = "the state became non-finite: the run is invalid"
        if why_invalid is not None:
            raise SimulationError(why_invalid)
    cols = (with_energies(columns, scheme, config.design.physical, config.swingup.kc)
            if energies is None else {**columns, **energies})
    traj = Trajectory(cols, {"config": config.to_dict(), "wall_time_s": wall})
    if metrics is None:
        metrics = run_metrics(traj, config.plant_params.track_half_length, config.control_period)
    metrics.update(extra if extra is not None else {"wall_time_s": wall, "design": config.design_source})
    traj.meta["metrics"] = metrics
    return RunResult(traj, metrics, scheme)


_STATE_COLUMNS = ("theta", "x_c", "theta_dot", "x_c_dot")


def simulate(config: RunConfig | None = None, plant: Plant | None = None,
             progress: Callable[[int, int], None] | None = None,
             recorder: Recorder | None = None, safety: SafetyEnvelope | bool | None = None,
             scheme: ControlScheme | None = None, keep_trajectory: bool = True,
             compiled: bool | None = None) -> RunResult:
    """Run ``config`` (default: the thesis's full explicit scheme on MuJoCo) and return the result.

    Parameters
    ----------
    config : RunConfig
        The run; defaults to :class:`RunConfig` ``()``.
    plant : Plant, optional
        Use this plant instead of building ``config.plant`` (e.g. a rig emulator).
    progress : callable, optional
        ``progress(k, n)`` callback.
    recorder : Recorder, optional
        Custom recorder (streaming sink). ``Recorder(sink=ParquetTrajectoryWriter(path), keep=False)``
        streams the rows to ``path`` in bounded memory; the metrics then come from the writer and the
        returned trajectory has no columns (read the file with :meth:`Trajectory.load`).
    safety : SafetyEnvelope or bool, optional
        Run inside the safety envelope of the rig path (:mod:`cartpole_mj.blocks.safety`); ``True`` builds and
        arms one from the plant's limits. While nothing trips the rows are identical to a run without
        it; its summary goes to ``metrics["safety"]``.
    scheme : ControlScheme, optional
        Run this scheme instead of the one ``config`` builds (e.g. the excitation of
        :mod:`cartpole_mj.sysid.excite`); the design check is skipped then.
    keep_trajectory : bool
        ``True`` (default): the result holds the whole trajectory. ``False``: the metrics are computed
        block by block as the run goes (:class:`~cartpole_mj.simulation.metrics.MetricsSink`, equal to
        the metrics
        of the kept trajectory) and no row is kept: memory does not grow with ``config.duration``; the
        returned trajectory has no columns (its ``meta`` holds the config and the metrics). Not with
        ``recorder`` (a recorder decides itself what it keeps).
    compiled : bool, optional
        The control period in compiled code where it has one (:func:`~cartpole_mj.simulation.loop.run_loop`;
        the same rows bit for bit); None: automatic (once loaded, or a run long enough to pay for
        loading it: :func:`~cartpole_mj.blocks.compiled.compiled_enabled`); False: the reference.

    Raises
    ------
    DesignError
        The run violates a design condition (:func:`check_design`), before anything runs.
    SimulationError
        The plant became invalid (:func:`~cartpole_mj.plant.health.instability_message`).
    """
    config = config or RunConfig()
    if not isinstance(keep_trajectory, bool):
        raise ParameterError("keep_trajectory", f"must be true or false, got {keep_trajectory!r}")
    if not keep_trajectory:
        if recorder is not None:
            raise ParameterError("keep_trajectory", "give either a recorder or keep_trajectory=False "
                                 "(a recorder decides itself what it keeps)")
        recorder = Recorder(sink=MetricsSink(), keep=False)
    stream = recorder.sink if recorder is not None and not recorder.keep else None
    if recorder is not None and not recorder.keep and not hasattr(stream, "finish"):
        raise ParameterError("recorder", "simulate() computes metrics from the kept rows or from a "
                             "streaming writer (ParquetTrajectoryWriter); for another streaming-only "
                             "recorder (keep=False) call run_loop() directly")
    checked: dict[str, Any] = {}
    if scheme is None:
        check_design(config)
    if plant is None:
        # a stop signal inside MuJoCo's argument conversion would come out as a TypeError (pybind11
        # swallows the KeyboardInterrupt and tries the next overload): recorded here, raised after
        with deferred():
            plant = make_plant(config)
    if scheme is None:
        checked = _design_check_metrics(config, getattr(plant, "sensors", None))
    scheme = scheme or make_scheme(config, plant)
    if stream is not None:
        bind_stream(config, scheme, stream)
    if safety is True:
        safety = SafetyEnvelope(SafetyConfig.for_limits(plant.limits, config.plant_params.track_half_length,
                                                        config.control_period))
        safety.arm()
    elif safety is False:
        safety = None
    wall = time.perf_counter()
    rec = run_loop(plant, scheme, config.x0, config.duration, config.x_ref, recorder, progress,
                   safety=safety, compiled=compiled)
    wall = time.perf_counter() - wall
    unstable = getattr(plant, "instability", None)
    extra = {**checked, **({"safety": safety.summary()} if safety is not None else {})}
    return finish_run(config, scheme, rec, wall, extra or None, unstable() if unstable is not None else None)


def batch_key(config: RunConfig) -> tuple[Any, ...]:
    """Runs that :func:`simulate_batch` can run together: same control period, substeps and periods,
    and the same model structure (inner loop and delays, :func:`~cartpole_mj.plant.model.structure`)."""
    from cartpole_mj.plant.model import structure
    from cartpole_mj.plant.mujoco_plant import substeps_for

    n = round(config.duration / config.control_period)
    p = config.plant_params
    return (config.control_period, substeps_for(config.control_period, p.timestep), n, *structure(p))


def per_run_only(config: RunConfig) -> bool:
    """Whether ``config``'s swing-up keeps per-run state on floats, so that it runs on the per-run loop
    and not in :func:`simulate_batch`: the robust preset (its
    :class:`~cartpole_mj.compose.adaptive.AdaptiveSwingUp`)
    and the laws registered with ``per_run=True``
    (:data:`cartpole_mj.compose.registry.SWINGUP_LAW_PER_RUN`)."""
    if config.swingup_law == DEFAULT_SWINGUP_LAW:
        return config.robust
    return config.swingup_law in SWINGUP_LAW_PER_RUN


def simulate_batch(configs: Sequence[RunConfig],
                   wrap: Callable[[Plant, list[int]], Plant] | None = None,
                   nthread: int = 1, compiled: bool | None = None) -> list[RunResult | Exception]:
    """Run many MuJoCo configurations at once: :func:`simulate` on ``(B,)`` arrays.

    The same loop, scheme, wrappers and checks as :func:`simulate`, evaluated on a
    :class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant` with the per-run schemes stacked
    (:meth:`ControlScheme.stacked`). Trajectories agree with :func:`simulate` of each configuration
    to round-off (numpy's ``sin``/``mod`` against ``math``'s in the last bit; the physics is
    bit-identical), ``tests/sweep/test_batch.py``.

    Parameters
    ----------
    configs : sequence of RunConfig
        MuJoCo runs of one :func:`batch_key`.
    wrap : callable, optional
        ``wrap(plant, runs)`` returns the batch plant wrapped for the configurations ``runs`` (indices
        into ``configs`` of the runs that passed :func:`check_design`), e.g. with
        :func:`~cartpole_mj.plant.sensing.wrap_plant` and per-run sensors, delays and impulses.
    nthread : int
        Threads of the MuJoCo batch.
    compiled : bool, optional
        The period of all runs in one compiled call where every run's blocks have a compiled form
        (:meth:`ControlScheme.stacked`; each run then bit for bit its one-run path); None: on unless
        ``CARTPOLE_MJ_COMPILED=0`` (whatever the batch's size or what the process loaded before, so
        that every executor of a sweep computes the same rows); False: numpy arrays. A compiled
        batch on a plain plant (no sensing wrappers, no PI loop or delays, ``nthread=1``) runs its
        periods inside MuJoCo's stepping (:mod:`cartpole_mj.plant.mujoco_batch_compiled`: the same
        rows bit for bit; runs MuJoCo reset or failed in are run again on the Python loop).

    Returns
    -------
    list
        Per configuration, in order, its :class:`RunResult` or the exception that failed it (a
        :class:`~cartpole_mj.design.errors.DesignError` before the run, a :class:`SimulationError`
        after it): one failed run never stops the others.
    """
    configs = list(configs)
    if not configs:
        return []
    if any(c.plant != "mujoco" for c in configs):
        raise ValueError("simulate_batch runs the mujoco plant only")
    if any(per_run_only(c) for c in configs):
        raise ValueError("simulate_batch does not run laws with per-run state (the robust preset, "
                         f"{', '.join(sorted(SWINGUP_LAW_PER_RUN))}): use simulate() per run")
    keys = {batch_key(c) for c in configs}
    if len(keys) != 1:
        raise ValueError(f"simulate_batch needs one control period / substeps / duration, got {keys}")
    out: list[RunResult | Exception | None] = [None] * len(configs)
    schemes: dict[int, ControlScheme] = {}
    for i, c in enumerate(configs):
        try:
            check_design(c)
            schemes[i] = make_scheme(c)
        except (DesignError, ParameterError) as exc:
            out[i] = exc
    idx = list(schemes)
    if idx:
        _run_batch(configs, idx, schemes, out, wrap, nthread, compiled)
    return out  # type: ignore[return-value]


def _run_batch(configs: list[RunConfig], idx: list[int], schemes: dict[int, ControlScheme],
               out: list[Any], wrap: Callable[[Plant, list[int]], Plant] | None, nthread: int,
               compiled: bool | None, callback: bool = True) -> None:
    """Run ``configs[idx]`` (their ``schemes``) as one batch and put each result into ``out[i]``.

    Where the batch is plain (no sensing wrappers, a plain MuJoCo plant, every block compiled, one
    thread) its periods run inside MuJoCo's stepping (:mod:`cartpole_mj.plant.mujoco_batch_compiled`),
    rows bit for bit those of the Python loop; the runs MuJoCo reset or failed in are run again here
    on the Python loop (``callback=False``).
    """
    from cartpole_mj.core.reference import StackedSchedule
    from cartpole_mj.plant.mujoco_batch import MuJoCoBatchPlant

    run = [configs[i] for i in idx]
    plant: Plant = MuJoCoBatchPlant([c.plant_params for c in run], run[0].control_period, nthread)
    if wrap is not None:
        plant = wrap(plant, idx)
    stacked = ControlScheme.stacked([schemes[i] for i in idx], [c.design.physical.l for c in run],
                                    compiled=compiled)
    x0 = ExplicitState(*(np.array([c.x0[j] for c in run]) for j in range(4)))
    reference = StackedSchedule([c.x_ref for c in run])
    fast = _batch_callback(plant, stacked, nthread) if callback else None
    wall = time.perf_counter()
    data = fast(plant, stacked, x0, run[0].duration, reference) if fast is not None else None
    redo: list[int] = []
    if data is not None:
        data, redo = data
        columns = {name: data[j] for j, name in enumerate(RECORDED)}  # (B, n + 1) each
    else:
        # rows of (B,) arrays packed every 256 periods: few Python tuples alive at once
        rec = run_loop(plant, stacked, x0, run[0].duration, reference, Recorder(chunk=256))
        columns = {name: col.T for name, col in rec.columns().items()}
    wall = (time.perf_counter() - wall) / len(run)
    invalid = plant.instability()
    final_mode = np.asarray(stacked.mode)
    again = set(redo)
    # every run's metrics and energies at once over the (B, n + 1) columns, block by block, equal to
    # run_metrics and with_energies of each run's
    per_run = batch_run_metrics(columns, np.array([c.plant_params.track_half_length for c in run]),
                                run[0].control_period)
    energies = batch_energies(columns, [schemes[i] for i in idx], run)
    for j, i in enumerate(idx):
        if j in again:
            continue
        sc = schemes[i]
        sc.mode = int(final_mode[j])
        cols = {name: np.ascontiguousarray(col[j]) for name, col in columns.items()}
        try:
            out[i] = _result(configs[i], cols, sc, wall, invalid[j],
                             {"wall_time_s": wall, "design": configs[i].design_source,
                              **_design_check_metrics(configs[i])}, metrics=per_run[j],
                             energies=energies[j])
        except SimulationError as exc:
            out[i] = exc
    if redo:  # MuJoCo reset these runs' state or raised in them: the Python loop, as alone
        sub = [idx[j] for j in redo]
        fresh = {i: make_scheme(configs[i]) for i in sub}
        _run_batch(configs, sub, fresh, out, wrap, nthread, compiled, callback=False)


def _batch_callback(plant: Plant, stacked: ControlScheme, nthread: int) -> Any:
    """:func:`~cartpole_mj.plant.mujoco_batch_compiled.run_compiled_batch` if the batch can run inside
    MuJoCo's stepping, else None (numba missing, a wrapped plant, a block without a compiled form)."""
    if getattr(stacked, "_compiled", None) is None:
        return None
    try:
        from cartpole_mj.plant.mujoco_batch_compiled import batch_compiled_reason, run_compiled_batch
    except ImportError:  # pragma: no cover - numba missing
        return None
    return run_compiled_batch if batch_compiled_reason(plant, stacked, nthread) is None else None
