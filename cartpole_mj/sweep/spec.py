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

    [grid]                  # full factorial over these lists
    r1 = [0.0, 0.0276]
    Ebar_star = [0.0, 1.44]

    [sample]                # n random points, combined with every grid point (paired design)
    n = 4
    m_p = { uniform = [0.1, 0.3] }     # also loguniform = [a, b], normal = [mu, sigma], choice = [...]

Parameter keys (:data:`PARAMETERS`): every :class:`~cartpole_mj.params.PlantParams` field (the plant),
``nominal_l / nominal_g / nominal_r1`` (the pendulum the controllers are designed for; by default the
*base* plant's, so the design stays fixed while the swept plant varies), the swing-up gains of
:class:`~cartpole_mj.params.SwingUpGains` (``Ebar_star``...), the selector thresholds,
``scheme / stabilizer / mode / plant``, the initial state ``theta0, x_c0, theta_dot0, x_c_dot0``,
the sensing keys of :class:`~cartpole_mj.plant.sensing.SensorSpec`, ``delay_ms``,
``impulse_time / impulse_dtheta_dot``, ``duration / control_period / x_ref``, and ``robust``
(true: the robust preset of :mod:`cartpole_mj.robust`; such runs use the per-run loop).

Every error is a :class:`SpecError` naming the file and the key (``smoke.toml: grid.m_p: ...``).
The expansion is deterministic: same file, same scenarios, same seeds.
"""

from __future__ import annotations

import functools
import itertools
import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from ..plant.sensing import VELOCITY_MODES, Impulse, SensorSpec, delay_steps
from ..reference import parse_schedule
from ..simulate import THESIS_X0, RunConfig

__all__ = [
    "ENGINES",
    "PARAMETERS",
    "Scenario",
    "SpecError",
    "SweepSpec",
    "load_spec",
    "parse_spec",
    "scenario_config",
]

ENGINES = ("batch", "loop")

_PLANT_KEYS = tuple(f.name for f in fields(PlantParams))
_SWINGUP_KEYS = tuple(f.name for f in fields(SwingUpGains))
_SELECTOR_KEYS = tuple(f.name for f in fields(SelectorThresholds))
_SENSOR_KEYS = tuple(f.name for f in fields(SensorSpec))
_STRING_KEYS = ("scheme", "stabilizer", "mode", "plant", "x_ref", "velocity")
_BOOL_KEYS = ("robust",)


def _defaults() -> dict[str, Any]:
    out: dict[str, Any] = {}
    out.update({k: getattr(PlantParams(), k) for k in _PLANT_KEYS})
    out.update({"nominal_l": None, "nominal_g": None, "nominal_r1": None})
    out.update({k: getattr(SwingUpGains(), k) for k in _SWINGUP_KEYS})
    out.update({k: getattr(SelectorThresholds(), k) for k in _SELECTOR_KEYS})
    out.update({"scheme": "explicit", "stabilizer": "", "mode": "full", "plant": "mujoco"})
    out.update({"theta0": THESIS_X0.theta, "x_c0": THESIS_X0.x_c, "theta_dot0": THESIS_X0.theta_dot,
                "x_c_dot0": THESIS_X0.x_c_dot})
    out.update({k: getattr(SensorSpec(), k) for k in _SENSOR_KEYS})
    out.update({"delay_ms": 0.0, "impulse_time": 0.0, "impulse_dtheta_dot": 0.0})
    out.update({"duration": 10.0, "control_period": 0.001, "x_ref": "0"})
    out["robust"] = False
    return out


PARAMETERS: dict[str, Any] = _defaults()
"""Every parameter key a spec may set, with its default (``None``: follow the base plant)."""

_SWEEP_KEYS = {"name", "seed", "repeats", "batch_size", "engine", "maps", "facet", "rrd_runs"}
_SECTIONS = {"sweep", "base", "grid", "sample"}
_DISTRIBUTIONS = {"uniform", "loguniform", "normal", "choice"}


class SpecError(ParameterError):
    """A spec file is invalid; ``field`` is ``"<file>: <section>.<key>"``."""

    def __init__(self, source: str, key: str, message: str) -> None:
        super().__init__(f"{source}: {key}", message)
        self.key = key
        self.source = source


@dataclass(frozen=True)
class Scenario:
    """One run of a sweep: its index, noise seed, work unit and the full parameter set."""

    run_id: int
    seed: int
    chunk: int
    params: dict[str, Any]

    def row(self) -> dict[str, Any]:
        """Flat record (``run_id, seed, chunk`` + every parameter) for the scenario table."""
        out: dict[str, Any] = {"run_id": self.run_id, "seed": self.seed, "chunk": self.chunk}
        for k, v in self.params.items():
            out[k] = math.nan if v is None else v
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

    @property
    def swept(self) -> tuple[str, ...]:
        """Keys that vary across scenarios (grid, then sample)."""
        return tuple(self.grid) + tuple(self.sample)

    def scenarios(self) -> list[Scenario]:
        """The expanded, validated scenario list (grid x samples x repeats), every seed resolved."""
        return _expand(self)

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
                         self.sample, self.maps, (), self.raw, self.facet)


def _err(spec_source: str, key: str, message: str) -> SpecError:
    return SpecError(spec_source, key, message)


def _value(source: str, where: str, key: str, value: Any) -> Any:
    """Type-check one parameter value (numbers to float, strings and booleans stay as they are)."""
    if key in _BOOL_KEYS:
        if not isinstance(value, bool):
            raise _err(source, where, f"must be true or false, got {value!r}")
        return value
    if key in _STRING_KEYS:
        if not isinstance(value, str):
            raise _err(source, where, f"must be a string, got {value!r}")
        if key == "velocity" and value not in VELOCITY_MODES:
            raise _err(source, where, f"must be one of {', '.join(VELOCITY_MODES)}, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _err(source, where, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise _err(source, where, f"must be finite, got {value!r}")
    return float(value)


def _int(source: str, where: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _err(source, where, f"must be an integer >= {minimum}, got {value!r}")
    return value


def _check_key(source: str, section: str, key: str) -> None:
    if key not in PARAMETERS:
        close = [p for p in PARAMETERS if p.lower().startswith(key[:3].lower())][:4]
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise _err(source, f"{section}.{key}", f"unknown parameter{hint}")


def parse_spec(data: dict[str, Any], source: str = "<spec>") -> SweepSpec:
    """Validate the parsed TOML ``data`` (``source`` names the file in error messages)."""
    for section in data:
        if section not in _SECTIONS:
            raise _err(source, section, f"unknown section; expected {', '.join(sorted(_SECTIONS))}")
    if "sweep" not in data or not isinstance(data["sweep"], dict):
        raise _err(source, "sweep", "missing [sweep] section")
    sw = data["sweep"]
    for key in sw:
        if key not in _SWEEP_KEYS:
            raise _err(source, f"sweep.{key}", f"unknown key; expected {', '.join(sorted(_SWEEP_KEYS))}")
    name = sw.get("name", Path(source).stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name) or ".." in name:
        raise _err(source, "sweep.name", "must be a plain name (letters, digits, '_', '-', '.'; it names "
                   f"the output folder sweeps/<name>), got {name!r}")
    seed = _int(source, "sweep.seed", sw.get("seed", 0), 0)
    repeats = _int(source, "sweep.repeats", sw.get("repeats", 1), 1)
    batch_size = _int(source, "sweep.batch_size", sw.get("batch_size", 16), 1)
    engine = sw.get("engine", "batch")
    if engine not in ENGINES:
        raise _err(source, "sweep.engine", f"must be one of {', '.join(ENGINES)}, got {engine!r}")

    seen: dict[str, str] = {}

    def claim(section: str, key: str) -> None:
        _check_key(source, section, key)
        if key in seen:
            raise _err(source, f"{section}.{key}", f"also set in [{seen[key]}]")
        seen[key] = section

    base_raw = data.get("base", {})
    if not isinstance(base_raw, dict):
        raise _err(source, "base", "must be a table")
    base = {}
    for key, value in base_raw.items():
        claim("base", key)
        base[key] = _value(source, f"base.{key}", key, value)

    grid_raw = data.get("grid", {})
    if not isinstance(grid_raw, dict):
        raise _err(source, "grid", "must be a table")
    grid: dict[str, list[Any]] = {}
    for key, values in grid_raw.items():
        claim("grid", key)
        if not isinstance(values, list) or not values:
            raise _err(source, f"grid.{key}", f"must be a non-empty list, got {values!r}")
        grid[key] = [_value(source, f"grid.{key}[{i}]", key, v) for i, v in enumerate(values)]
        if len(set(grid[key])) != len(grid[key]):
            raise _err(source, f"grid.{key}", "has repeated values")

    sample_raw = data.get("sample", {})
    if not isinstance(sample_raw, dict):
        raise _err(source, "sample", "must be a table")
    sample_n = 0
    sample: dict[str, dict[str, Any]] = {}
    for key, dist in sample_raw.items():
        if key == "n":
            sample_n = _int(source, "sample.n", dist, 1)
            continue
        claim("sample", key)
        sample[key] = _distribution(source, key, dist)
    if sample and not sample_n:
        raise _err(source, "sample.n", "missing: how many random points to draw")
    if sample_n and not sample:
        raise _err(source, "sample", "n is given but no parameter distribution")

    swept = tuple(grid) + tuple(sample)
    facet = sw.get("facet")
    maps = _maps(source, sw.get("maps"), tuple(k for k in swept if k != facet))
    rrd = sw.get("rrd_runs", [])
    if not isinstance(rrd, list):
        raise _err(source, "sweep.rrd_runs", f"must be a list of run ids, got {rrd!r}")
    rrd_runs = tuple(_int(source, f"sweep.rrd_runs[{i}]", r, 0) for i, r in enumerate(rrd))
    if facet is not None and (facet not in grid or any(facet in m for m in maps)):
        raise _err(source, "sweep.facet", f"must be a grid key not used by the maps, got {facet!r}")
    return SweepSpec(source, name, seed, repeats, batch_size, engine, base, grid, sample_n, sample,
                     maps, rrd_runs, data, facet)


def _distribution(source: str, key: str, dist: Any) -> dict[str, Any]:
    where = f"sample.{key}"
    if not isinstance(dist, dict) or len(dist) != 1:
        raise _err(source, where, "must be a table with one of uniform, loguniform, normal, choice")
    (kind, args), = dist.items()
    if kind not in _DISTRIBUTIONS:
        raise _err(source, where, f"unknown distribution {kind!r}; expected "
                   f"{', '.join(sorted(_DISTRIBUTIONS))}")
    if not isinstance(args, list) or not args:
        raise _err(source, f"{where}.{kind}", f"must be a non-empty list, got {args!r}")
    values = [_value(source, f"{where}.{kind}[{i}]", key, v) for i, v in enumerate(args)]
    if kind != "choice":
        if len(values) != 2 or any(isinstance(v, str) for v in values):
            raise _err(source, f"{where}.{kind}", "needs two numbers")
        a, b = values
        if kind in ("uniform", "loguniform") and not a < b:
            raise _err(source, f"{where}.{kind}", f"needs low < high, got {values!r}")
        if kind == "loguniform" and a <= 0:
            raise _err(source, f"{where}.{kind}", "needs low > 0")
        if kind == "normal" and b < 0:
            raise _err(source, f"{where}.{kind}", "needs sigma >= 0")
    return {"kind": kind, "args": values}


def _maps(source: str, raw: Any, swept: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    if raw is None:
        return ((swept[0], swept[1]),) if len(swept) >= 2 else ()
    if not isinstance(raw, list):
        raise _err(source, "sweep.maps", "must be a list of [x, y] key pairs")
    out = []
    for i, pair in enumerate(raw):
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
            raise _err(source, f"sweep.maps[{i}]", f"must be a pair of key names, got {pair!r}")
        for p in pair:
            if p not in swept:
                raise _err(source, f"sweep.maps[{i}]", f"{p!r} is not a swept key ({', '.join(swept)})")
        if pair[0] == pair[1]:
            raise _err(source, f"sweep.maps[{i}]", "needs two different keys")
        out.append((pair[0], pair[1]))
    return tuple(out)


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a TOML sweep spec."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(str(path), "file", "not UTF-8 text") from exc
    except OSError as exc:
        raise SpecError(str(path), "file", f"cannot read: {exc.strerror or exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(path), "syntax", str(exc)) from exc
    spec = parse_spec(data, path.name)
    spec.scenarios()  # validate every scenario before anything runs
    return spec


def _draw(spec: SweepSpec) -> list[dict[str, Any]]:
    """``sample_n`` random points; key order is the file's, each key from its own child seed."""
    if not spec.sample_n:
        return [{}]
    points: list[dict[str, Any]] = [{} for _ in range(spec.sample_n)]
    root = np.random.SeedSequence([spec.seed, 0x5A3F])
    for child, (key, dist) in zip(root.spawn(len(spec.sample)), spec.sample.items(), strict=True):
        rng = np.random.Generator(np.random.PCG64(child))
        a = dist["args"]
        kind = dist["kind"]
        if kind == "uniform":
            vals = rng.uniform(a[0], a[1], spec.sample_n)
        elif kind == "loguniform":
            vals = np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), spec.sample_n))
        elif kind == "normal":
            vals = rng.normal(a[0], a[1], spec.sample_n)
        else:
            idx = rng.integers(0, len(a), spec.sample_n)
            vals = [a[i] for i in idx]
        for p, v in zip(points, vals, strict=True):
            p[key] = v if isinstance(v, str) else float(v)
    return points


def _run_seed(master: int, run_id: int) -> int:
    return int(np.random.SeedSequence([master, run_id]).generate_state(1, dtype=np.uint32)[0])


def _expand(spec: SweepSpec) -> list[Scenario]:
    base = dict(PARAMETERS)
    base.update(spec.base)
    # the design stays the base plant's unless a nominal_* key says otherwise
    for k in ("l", "g", "r1"):
        if base[f"nominal_{k}"] is None:
            base[f"nominal_{k}"] = base[k]
    points = _draw(spec)
    keys = list(spec.grid)
    out: list[Scenario] = []
    run_id = 0
    for combo in itertools.product(*(spec.grid[k] for k in keys)):
        for point in points:
            for _ in range(spec.repeats):
                params = dict(base)
                params.update(zip(keys, combo, strict=True))
                params.update(point)
                scen = Scenario(run_id, _run_seed(spec.seed, run_id), run_id // spec.batch_size, params)
                _validate(spec, scen)
                out.append(scen)
                run_id += 1
    return out


def _where(spec: SweepSpec, key: str) -> str:
    for section, table in (("grid", spec.grid), ("sample", spec.sample), ("base", spec.base)):
        if key in table:
            return f"{section}.{key}"
    return f"(default).{key}"


_FIELD_TO_KEY = {"x0": "theta0", "l": "l", "r1": "r1", "g": "g", "impulse_time": "impulse_time",
                 "impulse_dtheta_dot": "impulse_dtheta_dot"}


@functools.lru_cache(maxsize=1024)
def _check_design(gains: SwingUpGains, nominal: Physical) -> None:
    from ..design.swingup import check_swingup

    check_swingup(gains, nominal)


@functools.lru_cache(maxsize=1024)
def _check_stabilizer(scheme: str, stabilizer: str | None, nominal: Physical, Q: tuple[float, ...],
                      R: float) -> None:
    """Design the stabiliser once per distinct design (LQR, gain matching, conditions)."""
    from ..schemes import DEFAULT_STABILIZER, DesignSpec, make_stabilizer

    make_stabilizer(stabilizer or DEFAULT_STABILIZER.get(scheme, "pid-pbc"), DesignSpec(nominal, Q, R))


def _validate(spec: SweepSpec, scen: Scenario) -> None:
    try:
        setup = scenario_config(scen.params)
    except ParameterError as exc:
        key = _FIELD_TO_KEY.get(exc.field, exc.field)
        msg = str(exc).split(": ", 1)[-1]
        raise SpecError(spec.source, _where(spec, key), f"{msg} (run {scen.run_id})") from exc
    from ..design.errors import DesignError

    try:
        _check_design(setup.config.swingup, setup.config.design.physical)
    except DesignError as exc:
        swept = [k for k in (*_SWINGUP_KEYS, "nominal_l", "nominal_g")
                 if k in spec.grid or k in spec.sample or k in spec.base]
        where = _where(spec, swept[0]) if swept else "(default).Ebar_star"
        raise SpecError(spec.source, where, f"swing-up design fails for run {scen.run_id}: {exc}") from exc
    cfg = setup.config
    try:
        _check_stabilizer(cfg.scheme, cfg.stabilizer, cfg.design.physical, tuple(cfg.Q), cfg.R)
    except (DesignError, ParameterError) as exc:
        swept = [k for k in ("nominal_l", "nominal_g", "nominal_r1", "stabilizer", "scheme")
                 if k in spec.grid or k in spec.sample or k in spec.base]
        where = _where(spec, swept[0]) if swept else "(default).stabilizer"
        raise SpecError(spec.source, where, f"stabiliser design fails for run {scen.run_id}: {exc}") from exc


@dataclass(frozen=True)
class RunSetup:
    """Everything one scenario needs: the run config and the plant wrappers' settings."""

    config: RunConfig
    sensors: SensorSpec
    delay_s: float
    impulse: Impulse | None
    seed: int = 0


def scenario_config(params: dict[str, Any], seed: int = 0) -> RunSetup:
    """Build the validated objects of one scenario from its flat parameter dict."""
    plant = PlantParams(**{k: params[k] for k in _PLANT_KEYS})
    try:
        nominal = Physical(params["nominal_l"], params["nominal_g"], params["nominal_r1"])
    except ParameterError as exc:
        raise ParameterError(f"nominal_{exc.field}", str(exc).split(": ", 1)[-1]) from exc
    swingup = SwingUpGains(**{k: params[k] for k in _SWINGUP_KEYS})
    selector = SelectorThresholds(**{k: params[k] for k in _SELECTOR_KEYS})
    sensors = SensorSpec(**{k: params[k] for k in _SENSOR_KEYS})
    from ..schemes import DEFAULT_STABILIZER, SCHEMES, STABILIZERS

    if params["scheme"] not in SCHEMES:
        raise ParameterError("scheme", f"unknown scheme {params['scheme']!r}; choose from "
                             f"{', '.join(SCHEMES)}")
    if params["stabilizer"]:
        stab = params["stabilizer"]
    elif params.get("robust", False):
        from ..robust import ROBUST_STABILIZER

        stab = ROBUST_STABILIZER
    else:
        stab = DEFAULT_STABILIZER[params["scheme"]]
    if stab not in STABILIZERS:
        raise ParameterError("stabilizer", f"unknown stabilizer {stab!r}; choose from "
                             f"{', '.join(STABILIZERS)}")
    x0 = (params["theta0"], params["x_c0"], params["theta_dot0"], params["x_c_dot0"])
    config = RunConfig(scheme=params["scheme"], stabilizer=stab, mode=params["mode"],
                       plant=params["plant"], plant_params=plant, nominal=nominal, swingup=swingup,
                       selector=selector, x0=x0, duration=params["duration"],
                       control_period=params["control_period"], x_ref=parse_schedule(params["x_ref"]),
                       robust=bool(params.get("robust", False)))
    from ..plant.mujoco_plant import substeps_for

    if config.plant == "mujoco":
        substeps_for(config.control_period, plant.timestep)
    delay_s = params["delay_ms"] * 1e-3
    delay_steps(delay_s, config.control_period)
    impulse = None
    if params["impulse_dtheta_dot"]:
        impulse = Impulse(params["impulse_time"], params["impulse_dtheta_dot"])
        if config.plant != "mujoco":
            raise ParameterError("impulse_dtheta_dot", "impulses need the mujoco plant")
    return RunSetup(config, sensors, delay_s, impulse, seed)
