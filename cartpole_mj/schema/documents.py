"""The TOML documents: experiment configs, sweep specs and the plant file, as pydantic models.

The models check the *shape* of a file (known keys, value types, per-key ranges, rules between keys
of one table); the records of :mod:`.params` check the values once they are combined (a variant on
top of ``[run]``, a sweep point on top of ``[base]``). The tables of record fields
(``[plant]``, ``[swingup]``...) are derived from the records by :func:`table_model`, so a field added
to :class:`~.params.PlantParams` is accepted (with its range) everywhere at once.
"""

from __future__ import annotations

import functools
import re
from dataclasses import fields
from typing import Annotated, Any, Literal, Union

from pydantic import (
    AfterValidator,
    Discriminator,
    Field,
    Strict,
    Tag,
    create_model,
    field_validator,
    model_validator,
)

from cartpole_mj.schema.core import Doc, Num, ParameterError, Range, Size, Str
from cartpole_mj.schema.limits import MAX_RUNS
from cartpole_mj.schema.params import (
    Impulse,
    Physical,
    PlantParams,
    SelectorThresholds,
    SensorSpec,
    SwingUpGains,
    _RunRules,
)

__all__ = [
    "ENGINES",
    "MAX_RUNS",
    "ExperimentDoc",
    "PlantFileDoc",
    "SpecDoc",
    "parameter_types",
    "table_model",
]

ENGINES = ("batch", "loop")
_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def _annotation(cls: type, name: str, ranges: bool = True) -> Any:
    """The declared type of field ``name`` of record ``cls`` (with its ranges, or only its kind)."""
    info = cls.__pydantic_fields__[name]  # type: ignore[attr-defined]
    if not ranges and info.annotation is float:
        return Num()
    return Annotated[info.annotation, *info.metadata] if info.metadata else info.annotation


def table_model(cls: type, name: str, only: tuple[str, ...] | None = None) -> type[Doc]:
    """A TOML table of some of the fields of ``cls``, each with its type and range (all optional)."""
    names = only or tuple(f.name for f in fields(cls))
    return create_model(name, __base__=Doc,
                        **{n: (_annotation(cls, n) | None, None) for n in names})  # type: ignore[call-overload]


def _by_type(branches: dict[str, Any]) -> Any:
    """A union chosen by the Python type of the value (``#text`` for strings, ``#table`` for tables,
    else ``#value``), so that errors come from the one branch that applies."""

    def pick(v: Any) -> str:
        if isinstance(v, str) and "#text" in branches:
            return "#text"
        if isinstance(v, dict) and "#table" in branches:
            return "#table"
        return "#value" if "#value" in branches else next(iter(branches))

    members = tuple(Annotated[t, Tag(k)] for k, t in branches.items())
    return Annotated[Union[members], Discriminator(pick)]  # noqa: UP007


# --- the plant file ------------------------------------------------------------------------------

PlantTable = table_model(PlantParams, "PlantTable")


class PlantFileDoc(Doc):
    """A plant file: one ``[plant]`` table of :class:`~.params.PlantParams` fields."""

    plant: PlantTable  # type: ignore[valid-type]


# --- experiment configs --------------------------------------------------------------------------

NominalTable = table_model(Physical, "NominalTable")
SwingUpTable = table_model(SwingUpGains, "SwingUpTable")
SelectorTable = table_model(SelectorThresholds, "SelectorTable")

_Opt = Num()


class X0Table(Doc):
    """Initial state; missing entries keep the thesis initial state (Section 4.3.6)."""

    theta: _Opt | None = None
    x_c: _Opt | None = None
    theta_dot: _Opt | None = None
    x_c_dot: _Opt | None = None
    theta_deg: _Opt | None = None
    theta_dot_deg: _Opt | None = None

    @model_validator(mode="after")
    def _either(self) -> X0Table:
        for rad, deg in (("theta", "theta_deg"), ("theta_dot", "theta_dot_deg")):
            if getattr(self, rad) is not None and getattr(self, deg) is not None:
                raise ParameterError(deg, f"give either {rad} or {deg}, not both")
        return self


_RUN_RULE_KEYS = ("scheme", "stabilizer", "mode", "duration", "control_period", "Q", "R")
XRef = _by_type({"#text": Str, "#value": Num()})


class RunTable(table_model(_RunRules, "_RunKeys", _RUN_RULE_KEYS)):  # type: ignore[misc]
    """The ``[run]`` table (and a variant's run keys): :class:`~cartpole_mj.compose.simulate.RunConfig`
    fields."""

    plant: Literal["mujoco", "snf"] | None = None
    x_ref: XRef | None = None  # type: ignore[valid-type]
    x0: X0Table | None = None
    robust: Annotated[bool, Strict()] | None = None
    design: Literal["plant", "nominal"] | None = None
    """Design source (``RunConfig.design_source``): the plant's own parameters or the nominal ones."""
    swingup: Str | None = None
    """A swing-up law by name (``"energy-pumping"``); the thesis gains are the ``[swingup]`` table."""


class VariantTable(RunTable):
    """One ``[[variants]]`` entry: a label, run keys and tables (``plant`` may be the kind or a table)."""

    label: Str | None = None
    plant: _by_type({"#text": Literal["mujoco", "snf"], "#table": PlantTable}) | None = None  # type: ignore[valid-type]
    nominal: NominalTable | None = None  # type: ignore[valid-type]
    # a string names the swing-up law (as in [run]); a table gives the thesis gains
    swingup: _by_type({"#text": Str, "#table": SwingUpTable}) | None = None  # type: ignore[valid-type]
    selector: SelectorTable | None = None  # type: ignore[valid-type]


def _law_not_here(value: str) -> str:
    raise ParameterError("", f"a swing-up law name ({value!r}) goes in [run] (swingup = {value!r}) or a "
                         "variant; the top-level [swingup] table holds the thesis law's gains")


_LawNotHere = Annotated[str, Strict(), AfterValidator(_law_not_here)]


class ExperimentDoc(Doc):
    """An experiment config (see :mod:`cartpole_mj.experiment.config`)."""

    name: Str | None = None
    title: Str | None = None
    thesis: Str | None = None
    thesis_result: Str | None = None
    figure: Literal["swingup", "stabilizer", "full"] | None = None
    plant_file: Str | None = None
    run: RunTable = Field(default_factory=RunTable)
    plant: PlantTable | None = None  # type: ignore[valid-type]
    nominal: NominalTable | None = None  # type: ignore[valid-type]
    swingup: _by_type({"#text": _LawNotHere, "#table": SwingUpTable}) | None = None  # type: ignore[valid-type]
    selector: SelectorTable | None = None  # type: ignore[valid-type]
    variants: list[VariantTable] | None = None

    @field_validator("name")
    @classmethod
    def _plain(cls, name: str | None) -> str | None:
        if name is not None and (not name or any(c in name for c in "/\\") or name.startswith(".")):
            raise ParameterError("", f"must be a plain file name, got {name!r}")
        return name


# --- sweep specs ---------------------------------------------------------------------------------

_RUN_KEY_TYPES: dict[str, Any] = {
    "scheme": Str, "stabilizer": Str, "mode": _annotation(_RunRules, "mode"),
    "plant": _annotation(_RunRules, "plant"), "x_ref": Str,
    "theta0": Num(), "x_c0": Num(), "theta_dot0": Num(), "x_c_dot0": Num(),
    "duration": Num(), "control_period": Num(),
    "delay_ms": Num(), "impulse_time": Num(), "impulse_dtheta_dot": Num(),
    "robust": Annotated[bool, Strict()],
    "swingup": Str,
    "design": Literal["plant", "nominal"],
}


@functools.cache
def parameter_types() -> dict[str, Any]:
    """Every sweep parameter key and the type of one value (its kind; ranges apply per scenario)."""
    out: dict[str, Any] = {}
    out.update({f.name: _annotation(PlantParams, f.name, ranges=False) for f in fields(PlantParams)})
    out.update({f"nominal_{f.name}": _annotation(Physical, f.name, ranges=False) for f in fields(Physical)})
    for cls in (SwingUpGains, SelectorThresholds, SensorSpec):
        out.update({f.name: _annotation(cls, f.name, ranges=False) for f in fields(cls)})
    out.update(_RUN_KEY_TYPES)
    assert {f"impulse_{f.name}" for f in fields(Impulse)} <= set(out)
    return out


def _suggest(key: str) -> str:
    close = [p for p in parameter_types() if p.lower().startswith(key[:3].lower())][:4]
    return f"unknown parameter (did you mean {', '.join(close)}?)" if close else "unknown parameter"


class _ParameterTable(Doc):
    @classmethod
    def unknown_key(cls, key: str) -> tuple[str, str]:
        return key, _suggest(key)


_Int0 = Annotated[int, Strict(), Range(0)]
_Int1 = Annotated[int, Strict(), Range(1)]
_Pair = Annotated[tuple[Str, ...], Strict(False), Size(2, "key names")]


class SweepTable(Doc):
    """The ``[sweep]`` table."""

    name: Str | None = None
    seed: _Int0 = 0
    repeats: _Int1 = 1
    batch_size: _Int1 = 16
    engine: Literal["batch", "loop"] = "batch"
    maps: list[_Pair] | None = None
    facet: Str | None = None
    rrd_runs: list[_Int0] = Field(default_factory=list)

    @field_validator("name")
    @classmethod
    def _plain(cls, name: str | None) -> str | None:
        if name is not None and (not _PLAIN_NAME.fullmatch(name) or ".." in name):
            raise ParameterError("", "must be a plain name (letters, digits, '_', '-', '.'; it names the "
                                 f"output folder sweeps/<name>), got {name!r}")
        return name


def _distribution(value_type: Any) -> type[Doc]:
    """``{ uniform = [a, b] }`` / loguniform / normal / ``choice = [...]`` for values of ``value_type``."""
    two = Annotated[tuple[Num(), ...], Strict(False), Size(2)]

    class Distribution(Doc):
        uniform: two | None = None  # type: ignore[valid-type]
        loguniform: two | None = None  # type: ignore[valid-type]
        normal: two | None = None  # type: ignore[valid-type]
        choice: Annotated[list[value_type], Field(min_length=1)] | None = None  # type: ignore[valid-type]

        @model_validator(mode="after")
        def _one(self) -> Distribution:
            given = sorted(self.model_fields_set)
            if len(given) != 1:
                raise ParameterError("", "must be a table with one of uniform, loguniform, normal, choice")
            kind = given[0]
            if kind in ("uniform", "loguniform") and not self.args[0] < self.args[1]:
                raise ParameterError(kind, f"needs low < high, got {list(self.args)!r}")
            if kind == "loguniform" and self.args[0] <= 0:
                raise ParameterError(kind, "needs low > 0")
            if kind == "normal" and self.args[1] < 0:
                raise ParameterError(kind, "needs sigma >= 0")
            return self

        @property
        def kind(self) -> str:
            """The distribution's name."""
            return next(iter(self.model_fields_set))

        @property
        def args(self) -> list[Any]:
            """Its parameters (``[low, high]``, ``[mu, sigma]`` or the choices)."""
            return list(getattr(self, self.kind))

        @classmethod
        def unknown_key(cls, key: str) -> tuple[str, str]:
            return "", f"unknown distribution {key!r}; expected choice, loguniform, normal, uniform"

    return Distribution


def _unique(values: list[Any]) -> list[Any]:
    if len(set(values)) != len(values):
        raise ParameterError("", "has repeated values")
    return values


@functools.cache
def _spec_tables() -> tuple[type[Doc], type[Doc], type[Doc]]:
    types = parameter_types()
    base = create_model("BaseTable", __base__=_ParameterTable, plant_file=(Str | None, None),
                        **{k: (t | None, None) for k, t in types.items()})  # type: ignore[call-overload]
    grid = create_model("GridTable", __base__=_ParameterTable, **{  # type: ignore[call-overload]
        k: (Annotated[list[t], Field(min_length=1), _Unique()] | None, None) for k, t in types.items()})
    dists = {}
    for t in types.values():
        key = repr(t)
        if key not in dists:
            dists[key] = _distribution(t)
    sample = create_model("SampleTable", __base__=_SampleBase, **{  # type: ignore[call-overload]
        k: (dists[repr(t)] | None, None) for k, t in types.items()})
    return base, grid, sample


class _Unique:
    """A list constraint: no repeated values."""

    def __get_pydantic_core_schema__(self, source: Any, handler: Any) -> Any:
        from pydantic_core import core_schema

        return core_schema.no_info_after_validator_function(_unique, handler(source))


class _SampleBase(_ParameterTable):
    n: _Int1 | None = None

    @model_validator(mode="after")
    def _n(self) -> _SampleBase:
        keys = self.model_fields_set - {"n"}
        if keys and self.n is None:
            raise ParameterError("n", "missing: how many random points to draw")
        if self.n is not None and not keys:
            raise ParameterError("", "n is given but no parameter distribution")
        return self

    def distributions(self) -> dict[str, Any]:
        """Swept key -> distribution, in file order."""
        return {k: getattr(self, k) for k in self.model_fields_set if k != "n"}


class SpecDoc:
    """A sweep spec: ``[sweep]``, ``[base]``, ``[grid]``, ``[sample]`` (validated by :meth:`validate`)."""

    SECTIONS = ("base", "grid", "sample", "sweep")

    def __init__(self, sweep: SweepTable, base: dict[str, Any], plant_file: str | None,
                 grid: dict[str, list[Any]], sample_n: int, sample: dict[str, Any]) -> None:
        self.sweep, self.base, self.plant_file = sweep, base, plant_file
        self.grid, self.sample_n, self.sample = grid, sample_n, sample

    @classmethod
    def validate(cls, data: dict[str, Any]) -> SpecDoc:
        """Check ``data`` (decoded TOML); raises ``pydantic.ValidationError`` or :class:`ParameterError`."""
        base_m, grid_m, sample_m = _spec_tables()
        root = create_model_cached(base_m, grid_m, sample_m)
        doc = root.model_validate(data)

        def in_file_order(table: Any, raw: Any) -> dict[str, Any]:
            if table is None:
                return {}
            keys = [k for k in (raw or {}) if k in table.model_fields_set]
            return {k: getattr(table, k) for k in keys}

        base = in_file_order(doc.base, data.get("base"))
        plant_file = base.pop("plant_file", None)
        grid = in_file_order(doc.grid, data.get("grid"))
        sample = {k: v for k, v in in_file_order(doc.sample, data.get("sample")).items() if k != "n"}
        seen: dict[str, str] = {}
        for section, table in (("base", base), ("grid", grid), ("sample", sample)):
            for key in table:
                if key in seen:
                    raise ParameterError(f"{section}.{key}", f"also set in [{seen[key]}]")
                seen[key] = section
        n = doc.sample.n if doc.sample is not None and doc.sample.n is not None else 0
        out = cls(doc.sweep, base, plant_file, grid, n, sample)
        out._check_maps()
        return out

    @property
    def swept(self) -> tuple[str, ...]:
        """Keys that vary across scenarios (grid, then sample)."""
        return tuple(self.grid) + tuple(self.sample)

    @property
    def maps(self) -> tuple[tuple[str, str], ...]:
        """The robustness maps: the given pairs, or the first two swept keys (facet excluded)."""
        swept = tuple(k for k in self.swept if k != self.sweep.facet)
        if self.sweep.maps is None:
            return ((swept[0], swept[1]),) if len(swept) >= 2 else ()
        return tuple((a, b) for a, b in self.sweep.maps)

    def _check_maps(self) -> None:
        facet = self.sweep.facet
        swept = tuple(k for k in self.swept if k != facet)
        for i, (a, b) in enumerate(self.sweep.maps or ()):
            for p in (a, b):
                if p not in swept:
                    raise ParameterError(f"sweep.maps[{i}]", f"{p!r} is not a swept key ({', '.join(swept)})")
            if a == b:
                raise ParameterError(f"sweep.maps[{i}]", "needs two different keys")
        if facet is not None and (facet not in self.grid or any(facet in m for m in self.maps)):
            raise ParameterError("sweep.facet", f"must be a grid key not used by the maps, got {facet!r}")


@functools.cache
def create_model_cached(base: type[Doc], grid: type[Doc], sample: type[Doc]) -> type[Doc]:
    """The root model of a sweep spec (built once)."""
    return create_model("SweepSpecDoc", __base__=Doc, sweep=(SweepTable, ...), base=(base | None, None),
                        grid=(grid | None, None), sample=(sample | None, None))
