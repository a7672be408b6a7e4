"""Sweep specification: a TOML file of grids and seeded random samples, validated and expanded.

File layout (every section optional but ``[sweep]``)::

    [sweep]
    name = "smoke"          # used in titles
    seed = 1                # master seed: random samples and every run's noise seed derive from it
    repeats = 1             # runs per parameter point (each with its own noise seed)
    batch_size = 16         # runs per work unit (one batch-engine call, one Parquet part)
    engine = "batch"        # "batch" (many models stepped at once) or "loop" (simulate() per run)
    maps = [["r1", "Ebar_star"]]   # robustness maps: pairs of swept keys (default: the first two)
    facet = "stabilizer"    # optional: one map per value of this grid key

    [base]                  # fixed values of any parameter key
    duration = 10.0
    plant_file = "rig.toml" # optional: plant keys from a plant file (relative to this spec);
                            # keys given here, in [grid] or in [sample] win over the file

    [grid]                  # full factorial over these lists
    r1 = [0.0, 0.0276]
    Ebar_star = [0.0, 1.44]

    [sample]                # n random points, combined with every grid point (paired design)
    n = 4
    m_p = { uniform = [0.1, 0.3] }     # also loguniform = [a, b], normal = [mu, sigma], choice = [...]

Parameter keys (:data:`PARAMETERS`): every :class:`~cartpole_mj.core.params.PlantParams` field (the plant),
``design`` (the design source, :attr:`cartpole_mj.compose.simulate.RunConfig.design_source`:
``"plant"``, the default unless a ``nominal_*`` key is given, designs every row on its own plant
wherever its values are written, [base], [grid], [sample] or a plant file; ``"nominal"`` keeps the
thesis's design fixed while the swept plant varies),
``nominal_l / nominal_g / nominal_r1`` (with ``design = "nominal"``: the pendulum the controllers are
designed for, default the thesis's), the swing-up gains of
:class:`~cartpole_mj.core.params.SwingUpGains` (``Ebar_star``...), the selector thresholds,
``scheme / stabilizer / mode / plant``, the initial state ``theta0, x_c0, theta_dot0, x_c_dot0``,
the sensing keys of :class:`~cartpole_mj.plant.sensing.SensorSpec`, ``delay_ms``,
``impulse_time / impulse_dtheta_dot``, ``duration / control_period / x_ref``, ``robust``
(true: the robust preset of :mod:`cartpole_mj.compose.robust`; with the thesis law such runs use the per-run
loop) and ``swingup`` (a swing-up law by name, :data:`cartpole_mj.compose.registry.SWINGUP_LAWS`; default
``thesis``; any other law hands over through the basin selector, stabiliser LQR unless
``stabilizer`` names one, and runs in the batch engine). The swing-up *gains* of the thesis law are
the flat keys ``kc, kE, ...`` above, so ``swingup`` names only the law.

Every error is a :class:`SpecError` naming the file and the key (``smoke.toml: grid.m_p: ...``);
the file's shape is checked by :class:`cartpole_mj.schema.documents.SpecDoc`, each scenario by the
records of :mod:`cartpole_mj.schema`. The expansion is deterministic: same file, same scenarios,
same seeds. It is lazy (:meth:`SweepSpec.iter_scenarios`), and a spec of more than
:data:`MAX_RUNS` runs (:meth:`SweepSpec.count`, computed without expanding) is refused unless the
caller raises the cap (``cartpole-mj sweep --max-runs N``).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections import ChainMap
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.compose.simulate import THESIS_X0, RunConfig, resolve_design_source
from cartpole_mj.core.params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.core.reference import parse_schedule
from cartpole_mj.plant.sensing import Impulse, SensorSpec
from cartpole_mj.schema import delay_periods, in_file, load_plant_file, located, read_toml
from cartpole_mj.schema.documents import ENGINES, MAX_RUNS, SpecDoc

__all__ = [
    "ENGINES",
    "MAX_RUNS",
    "PARAMETERS",
    "Scenario",
    "SpecError",
    "SweepSpec",
    "load_spec",
    "parse_spec",
    "scenario_config",
]

_PLANT_KEYS = tuple(f.name for f in fields(PlantParams))
_SWINGUP_KEYS = tuple(f.name for f in fields(SwingUpGains))
_SELECTOR_KEYS = tuple(f.name for f in fields(SelectorThresholds))
_SENSOR_KEYS = tuple(f.name for f in fields(SensorSpec))
_DRAW_BLOCK = 4096
"""Random sample points are drawn (and redrawn) in blocks of this many: bounded memory."""


def _defaults() -> dict[str, Any]:
    out: dict[str, Any] = {}
    out.update({k: getattr(PlantParams(), k) for k in _PLANT_KEYS})
    out.update({f"nominal_{f.name}": None for f in fields(Physical)})
    out.update({k: getattr(SwingUpGains(), k) for k in _SWINGUP_KEYS})
    out.update({k: getattr(SelectorThresholds(), k) for k in _SELECTOR_KEYS})
    out.update({"scheme": "explicit", "stabilizer": "", "mode": "full", "plant": "mujoco",
                "design": None})
    out.update({"theta0": THESIS_X0.theta, "x_c0": THESIS_X0.x_c, "theta_dot0": THESIS_X0.theta_dot,
                "x_c_dot0": THESIS_X0.x_c_dot})
    out.update({k: getattr(SensorSpec(), k) for k in _SENSOR_KEYS})
    out.update({"delay_ms": 0.0, "impulse_time": 0.0, "impulse_dtheta_dot": 0.0})
    out.update({"duration": 10.0, "control_period": 0.001, "x_ref": "0"})
    out["robust"] = False
    out["swingup"] = "thesis"
    return out


PARAMETERS: dict[str, Any] = _defaults()
"""Every parameter key a spec may set, with its default (``None``: follow the base plant)."""


class SpecError(ParameterError):
    """A spec file is invalid; ``field`` is ``"<file>: <section>.<key>"``."""

    def __init__(self, source: str, key: str, message: str) -> None:
        super().__init__(f"{source}: {key}", message)
        self.key = key
        self.source = source


def _flat(params: Mapping[str, Any]) -> Mapping[str, Any]:
    """``params`` as one dict, keys in the order and with the values a :class:`ChainMap` iterates
    them (base keys first, a point's own keys override), without its per-key lookups through every
    map (a row of a sweep was 1 ms of lookups, in the driver and in the workers)."""
    if not isinstance(params, ChainMap):
        return params
    out: dict[str, Any] = {}
    for m in reversed(params.maps):
        out.update(m)
    return out


@dataclass(frozen=True)
class Scenario:
    """One run of a sweep: its index, noise seed, work unit and the full parameter set.

    ``params`` is a read-only view: the point's own values over the sweep's shared base values.
    """

    run_id: int
    seed: int
    chunk: int
    params: Mapping[str, Any]

    def row(self) -> dict[str, Any]:
        """Flat record (``run_id, seed, chunk`` + every parameter) for the scenario table."""
        out: dict[str, Any] = {"run_id": self.run_id, "seed": self.seed, "chunk": self.chunk}
        for k, v in _flat(self.params).items():
            out[k] = math.nan if v is None else v
        out["design"] = design_source(self.params)
        return out


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep (see module docstring)."""

    source: str
    name: str
    seed: int
    repeats: int
    batch_size: int
    engine: str
    base: dict[str, Any]
    grid: dict[str, list[Any]]
    sample_n: int
    sample: dict[str, dict[str, Any]]
    maps: tuple[tuple[str, str], ...]
    rrd_runs: tuple[int, ...] = ()
    raw: dict[str, Any] = field(default_factory=dict, repr=False)
    facet: str | None = None
    plant_file: str | None = None
    """The ``[base] plant_file`` as written; its values are in ``base`` (explicit keys win)."""
    plant_file_keys: tuple[str, ...] = ()
    """The plant keys whose base value came from the plant file."""
    validated: bool = field(default=False, compare=False, repr=False)
    """Every scenario was checked already (:func:`load_spec`): :meth:`scenarios` does not check
    them a second time (for 512 runs that was ~0.5 s before the first chunk could start)."""

    @property
    def swept(self) -> tuple[str, ...]:
        """Keys that vary across scenarios (grid, then sample)."""
        return tuple(self.grid) + tuple(self.sample)

    def count(self) -> int:
        """Number of runs (grid points x sample points x repeats), computed without expanding."""
        return math.prod(len(v) for v in self.grid.values()) * max(self.sample_n, 1) * self.repeats

    def size_text(self) -> str:
        """How the count arises, e.g. ``grid 1000 x 1000 x 1000, sample.n 1, repeats 1``."""
        axes = " x ".join(str(len(v)) for v in self.grid.values()) or "1"
        return f"grid {axes}, sample.n {max(self.sample_n, 1)}, repeats {self.repeats}"

    def check_size(self, max_runs: int = MAX_RUNS) -> int:
        """The run count; :class:`SpecError` (one line: the count, the cap, the option) above ``max_runs``."""
        n = self.count()
        if n > max_runs:
            raise SpecError(self.source, "sweep", f"expands to {n:,} runs ({self.size_text()}), above the "
                            f"cap of {max_runs:,} runs; raise it with cartpole-mj sweep --max-runs {n}")
        return n

    def _points(self) -> Iterator[tuple[int, Mapping[str, Any]]]:
        """Each distinct parameter point with the run id of its first repeat."""
        base = dict(PARAMETERS)
        base.update(self.base)
        # the design source (RunConfig.design_source): "plant" designs every row on its own plant
        # (grid, sample, base and plant file alike); "nominal" on the thesis's nominal pendulum unless
        # nominal_* keys say otherwise
        if base.get("design") == "nominal":
            thesis = asdict(PlantParams().nominal())
            for k in ("l", "g", "r1"):
                if base[f"nominal_{k}"] is None:
                    base[f"nominal_{k}"] = thesis[k]
        keys = list(self.grid)
        run_id = 0
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            for point in _draw(self):
                own = dict(zip(keys, combo, strict=True))
                own.update(point)
                yield run_id, ChainMap(own, base)
                run_id += self.repeats

    def iter_scenarios(self, validate: bool = True) -> Iterator[Scenario]:
        """The scenarios (grid x samples x repeats, every seed resolved), generated one at a time.

        With ``validate`` each distinct parameter point is checked (:func:`scenario_config` and the
        design conditions) before its runs are yielded; errors are :class:`SpecError` naming the key.
        """
        for first, params in self._points():
            if validate:
                _validate(self, first, params)
            for run_id in range(first, first + self.repeats):
                yield Scenario(run_id, _run_seed(self.seed, run_id), run_id // self.batch_size, params)

    def scenarios(self) -> list[Scenario]:
        """The expanded, validated scenario list (see :meth:`iter_scenarios`; checked once)."""
        return list(self.iter_scenarios(validate=not self.validated))

    def validate_all(self) -> int:
        """Check every distinct parameter point (streaming: nothing is kept); returns the run count."""
        for first, params in self._points():
            _validate(self, first, params)
        return self.count()

    def shrink(self, per_axis: int = 2, duration: float | None = None,
               sample_n: int | None = None) -> SweepSpec:
        """A smaller copy for CI: ``per_axis`` evenly spread values of each numeric grid axis
        (ends included; string axes such as ``stabilizer`` are kept whole), fewer samples."""
        grid = {}
        for k, values in self.grid.items():
            if len(values) <= per_axis or isinstance(values[0], str):
                grid[k] = list(values)
            else:
                idx = np.unique(np.linspace(0, len(values) - 1, per_axis).round().astype(int))
                grid[k] = [values[i] for i in idx]
        base = dict(self.base)
        if duration is not None:
            base["duration"] = float(duration)
        return SweepSpec(self.source, self.name, self.seed, 1, self.batch_size, self.engine, base,
                         grid, min(self.sample_n, sample_n if sample_n is not None else self.sample_n),
                         self.sample, self.maps, (), self.raw, self.facet, self.plant_file,
                         self.plant_file_keys)


def parse_spec(data: dict[str, Any], source: str = "<spec>", root: str | Path | None = None,
               max_runs: int = MAX_RUNS, plant_file: str | Path | None = None) -> SweepSpec:
    """Validate the parsed TOML ``data`` (``source`` names the file in error messages).

    ``root`` is the directory a ``[base] plant_file`` is relative to (default: the current one).
    ``plant_file`` (``cartpole-mj sweep --plant-file``) is the base plant instead of the spec's
    ``[base] plant_file``; the spec's explicit keys still override it.
    The run count is checked against ``max_runs`` before anything is expanded.
    """
    doc = in_file(source, SpecError, lambda: SpecDoc.validate(data))
    sw = doc.sweep
    base = dict(doc.base)
    file_keys: tuple[str, ...] = ()
    if plant_file is not None:
        doc.plant_file = str(plant_file)
        root = None
    if doc.plant_file is not None:
        path = Path(root or ".") / doc.plant_file
        plant = load_plant_file(path)  # errors name the plant file and its key
        file_keys = tuple(k for k in _PLANT_KEYS if k not in base)
        base = {**{k: getattr(plant, k) for k in file_keys}, **base}
    sample = {k: {"kind": d.kind, "args": d.args} for k, d in doc.sample.items()}
    spec = SweepSpec(source, sw.name or Path(source).stem, sw.seed, sw.repeats, sw.batch_size, sw.engine,
                     base, doc.grid, doc.sample_n, sample, doc.maps, tuple(sw.rrd_runs), data, sw.facet,
                     doc.plant_file, file_keys)
    spec.check_size(max_runs)
    return spec


def load_spec(path: str | Path, max_runs: int = MAX_RUNS, plant_file: str | Path | None = None) -> SweepSpec:
    """Read and validate a TOML sweep spec, every scenario included (streaming, nothing is kept).

    A spec of more than ``max_runs`` runs is refused before anything is expanded. ``plant_file``
    replaces the spec's ``[base] plant_file`` (:func:`parse_spec`).
    """
    path = Path(path)
    spec = parse_spec(read_toml(path, SpecError, path.name), path.name, path.parent, max_runs, plant_file)
    spec.validate_all()  # validate every scenario before anything runs
    return replace(spec, validated=True)


def _draw(spec: SweepSpec) -> Iterator[dict[str, Any]]:
    """The ``sample_n`` random points, generated in blocks (bounded memory); key order is the
    file's, each key from its own child seed (the same numbers as drawing all at once)."""
    if not spec.sample_n:
        yield {}
        return
    root = np.random.SeedSequence([spec.seed, 0x5A3F])
    rngs = [np.random.Generator(np.random.PCG64(child)) for child in root.spawn(len(spec.sample))]
    done = 0
    while done < spec.sample_n:
        m = min(_DRAW_BLOCK, spec.sample_n - done)
        cols: dict[str, Any] = {}
        for rng, (key, dist) in zip(rngs, spec.sample.items(), strict=True):
            a, kind = dist["args"], dist["kind"]
            if kind == "uniform":
                cols[key] = rng.uniform(a[0], a[1], m).tolist()
            elif kind == "loguniform":
                cols[key] = np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), m)).tolist()
            elif kind == "normal":
                cols[key] = rng.normal(a[0], a[1], m).tolist()
            else:
                cols[key] = [a[i] for i in rng.integers(0, len(a), m)]
        for i in range(m):
            yield {k: v[i] for k, v in cols.items()}
        done += m


def _run_seed(master: int, run_id: int) -> int:
    return int(np.random.SeedSequence([master, run_id]).generate_state(1, dtype=np.uint32)[0])


def _where(spec: SweepSpec, key: str) -> str:
    """The spec key a parameter's value came from (``grid.m_p``, ``base.plant_file (...)``...)."""
    for section, table in (("grid", spec.grid), ("sample", spec.sample)):
        if key in table:
            return f"{section}.{key}"
    if key in spec.plant_file_keys:
        return f"base.plant_file ({spec.plant_file}: plant.{key})"
    if key in spec.base:
        return f"base.{key}"
    return f"(default).{key}"


@functools.lru_cache(maxsize=1024)
def _check_design(gains: SwingUpGains, nominal: Physical) -> None:
    from cartpole_mj.design.swingup import check_swingup

    check_swingup(gains, nominal)


@functools.lru_cache(maxsize=1024)
def _check_stabilizer(scheme: str, stabilizer: str | None, nominal: Physical, Q: tuple[float, ...],
                      R: float) -> None:
    """Design the stabiliser once per distinct design (LQR, gain matching, conditions)."""
    from cartpole_mj.compose.registry import DEFAULT_STABILIZER, DesignSpec, make_stabilizer

    make_stabilizer(stabilizer or DEFAULT_STABILIZER.get(scheme, "pid-pbc"), DesignSpec(nominal, Q, R))


def _validate(spec: SweepSpec, run_id: int, params: Mapping[str, Any]) -> None:
    try:
        setup = scenario_config(params)
    except ParameterError as exc:
        raise SpecError(spec.source, _where(spec, exc.field), f"{exc.message} (run {run_id})") from exc
    from cartpole_mj.design.errors import DesignError

    try:
        _check_design(setup.config.swingup, setup.config.design.physical)
    except DesignError as exc:
        swept = [k for k in (*_SWINGUP_KEYS, "nominal_l", "nominal_g")
                 if k in spec.grid or k in spec.sample or k in spec.base]
        where = _where(spec, swept[0]) if swept else "(default).Ebar_star"
        raise SpecError(spec.source, where, f"swing-up design fails for run {run_id}: {exc}") from exc
    cfg = setup.config
    try:
        _check_stabilizer(cfg.scheme, cfg.stabilizer, cfg.design.physical, tuple(cfg.Q), cfg.R)
    except (DesignError, ParameterError) as exc:
        swept = [k for k in ("nominal_l", "nominal_g", "nominal_r1", "stabilizer", "scheme")
                 if k in spec.grid or k in spec.sample or k in spec.base]
        where = _where(spec, swept[0]) if swept else "(default).stabilizer"
        raise SpecError(spec.source, where, f"stabiliser design fails for run {run_id}: {exc}") from exc


@dataclass(frozen=True)
class RunSetup:
    """Everything one scenario needs: the run config and the plant wrappers' settings."""

    config: RunConfig
    sensors: SensorSpec
    delay_s: float
    impulse: Impulse | None
    seed: int = 0


def design_source(params: Mapping[str, Any]) -> str:
    """The design source of a scenario, resolved as :class:`RunConfig` resolves it: the ``design`` key,
    else ``"nominal"`` when a ``nominal_*`` key is given, else ``"plant"``."""
    given = any(params.get(k) is not None for k in ("nominal_l", "nominal_g", "nominal_r1"))
    return resolve_design_source(params.get("design") or None, given)


def scenario_config(params: Mapping[str, Any], seed: int = 0) -> RunSetup:
    """Build the validated objects of one scenario from its flat parameter mapping.

    The records check every value (:mod:`cartpole_mj.schema`); a :class:`ParameterError` names the
    parameter key (``nominal_l``, ``impulse_time``, ``delay_ms`` in ms as given...).
    """
    plant = PlantParams(**{k: params[k] for k in _PLANT_KEYS})
    given = [k for k in ("nominal_l", "nominal_g", "nominal_r1") if params[k] is not None]
    design = design_source(params)
    nominal = None
    if design == "nominal" or given:
        if design != "nominal":
            raise ParameterError(given[0], "a nominal pendulum is a design on nominal parameters: "
                                 "drop it or use design = \"nominal\"")
        thesis = PlantParams().nominal()
        try:
            nominal = Physical(*(thesis_v if params[f"nominal_{k}"] is None else params[f"nominal_{k}"]
                                 for k, thesis_v in (("l", thesis.l), ("g", thesis.g), ("r1", thesis.r1))))
        except ParameterError as exc:
            raise located(exc, "nominal_") from exc
    swingup = SwingUpGains(**{k: params[k] for k in _SWINGUP_KEYS})
    selector = SelectorThresholds(**{k: params[k] for k in _SELECTOR_KEYS})
    sensors = SensorSpec(**{k: params[k] for k in _SENSOR_KEYS})
    from cartpole_mj.compose.registry import DEFAULT_STABILIZER

    x0 = (params["theta0"], params["x_c0"], params["theta_dot0"], params["x_c_dot0"])
    robust = bool(params.get("robust", False))
    law = params.get("swingup", "thesis")
    if params["stabilizer"]:
        stab = params["stabilizer"]
    elif robust or law != "thesis":
        from cartpole_mj.compose.robust import ROBUST_STABILIZER

        stab = ROBUST_STABILIZER
    else:
        stab = DEFAULT_STABILIZER.get(params["scheme"])
    config = RunConfig(scheme=params["scheme"], stabilizer=stab,
                       mode=params["mode"], plant=params["plant"], plant_params=plant, nominal=nominal,
                       design_source=design,
                       swingup=swingup, selector=selector, x0=x0, duration=params["duration"],
                       control_period=params["control_period"], x_ref=parse_schedule(params["x_ref"]),
                       robust=robust, swingup_law=law)
    delay_periods(params["delay_ms"], config.control_period)  # in ms, as the spec gives it
    impulse = None
    if params["impulse_dtheta_dot"]:
        impulse = Impulse(params["impulse_time"], params["impulse_dtheta_dot"])
        if config.plant != "mujoco":
            raise ParameterError("impulse_dtheta_dot", "impulses need the mujoco plant")
    return RunSetup(config, sensors, params["delay_ms"] * 1e-3, impulse, seed)
