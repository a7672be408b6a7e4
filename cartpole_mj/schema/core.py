"""The schema's building blocks: the error type, field constraints, records and the error translator.

Everything else in :mod:`cartpole_mj.schema` is declared with these:

* :class:`ParameterError` ``(field, message)``: the one exception the library raises for bad input.
* :class:`Range` (a pydantic constraint) and :func:`Num` (a strict, finite float with ranges, a unit
  and a description): a field's type, range and documentation in one annotation.
* :func:`record`: a frozen, slotted pydantic dataclass whose constructor raises
  :class:`ParameterError` naming the field (``dataclasses.fields``/``replace``, hashing, equality,
  ``copy.copy`` and pickling work as on a stdlib dataclass).
* :class:`Doc`: the base of the TOML document models (strict, unknown keys refused).
* :func:`parameter_error`: one pydantic ``ValidationError`` -> one :class:`ParameterError` whose
  field is the TOML path of the first problem (``variants[1].plant.r1``), with a message in the
  project's style (``must be in [0, 10], got -0.1``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

import pydantic
import pydantic.dataclasses
from pydantic import ConfigDict, Field, GetCoreSchemaHandler, ValidationError, model_validator
from pydantic_core import PydanticCustomError, core_schema

from cartpole_mj.schema.errors import ParameterError, located

__all__ = [
    "Doc",
    "Num",
    "ParameterError",
    "Range",
    "Size",
    "Str",
    "in_file",
    "located",
    "parameter_error",
    "record",
    "whole_multiple",
]


@dataclass(frozen=True, slots=True)
class Range:
    """A bound on a number: ``lo <= x <= hi`` (``<`` where open); ``note`` explains it in the message.

    Used as ``Annotated[float, Range(0, 10)]``; several ranges may be stacked (the first that fails
    is reported).
    """

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    note: str = ""

    def holds(self, x: float) -> bool:
        """Whether ``x`` satisfies the bound."""
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        return not (self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi))

    def describe(self) -> str:
        """``in [0, 10]``, ``> 0``, ``>= 1``... (the text after "must be")."""
        if self.lo is not None and self.hi is not None:
            return (f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        return f"{'<' if self.hi_open else '<='} {self.hi:g}"

    def check(self, x: Any) -> Any:
        """Pass ``x`` through or raise the pydantic error pydantic locates at the field."""
        if not self.holds(x):
            raise PydanticCustomError("range", "must be {bound}{note}, got {value}",
                                      {"bound": self.describe(), "note": self.note, "value": repr(x)})
        return x

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> Any:
        return core_schema.no_info_after_validator_function(self.check, handler(source))


@dataclass(frozen=True, slots=True)
class Size:
    """An array of exactly ``n`` entries (``Annotated[tuple[float, ...], Size(4)]``)."""

    n: int
    what: str = "numbers"

    def check(self, x: Any) -> Any:
        """Pass ``x`` through or raise the located pydantic error."""
        if len(x) != self.n:
            raise PydanticCustomError("size", "must be {n} {what}, got {got}",
                                      {"n": self.n, "what": self.what, "got": len(x)})
        return x

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> Any:
        return core_schema.no_info_after_validator_function(self.check, handler(source))


def Num(*ranges: Range, unit: str = "", doc: str = "") -> Any:
    """A strict finite float (ints accepted, bools and strings refused) within ``ranges``."""
    return Annotated[float, pydantic.Strict(), pydantic.AllowInfNan(False), *ranges,
                     Field(description=doc, json_schema_extra={"unit": unit} if unit else None)]


Str = Annotated[str, pydantic.Strict()]
"""A TOML string (numbers are not turned into strings)."""

_RECORD_CONFIG = ConfigDict(strict=True, allow_inf_nan=False, extra="forbid", revalidate_instances="never")


def record(cls: type | None = None, *, error_prefix: str = "") -> Any:
    """Decorate a class into a frozen, slotted pydantic dataclass raising :class:`ParameterError`.

    ``error_prefix`` is put before field names in errors (``Impulse.time`` is reported as
    ``impulse_time``, the name the user writes).
    """

    def wrap(c: type) -> type:
        out = pydantic.dataclasses.dataclass(frozen=True, slots=True, config=_RECORD_CONFIG)(c)
        init = out.__init__
        names = tuple(f.name for f in dataclasses.fields(out))

        @functools.wraps(init)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:  # noqa: N807
            if args:  # by name, so that errors name the field rather than the position
                if len(args) > len(names):
                    raise ParameterError(error_prefix + out.__name__, f"takes at most {len(names)} "
                                         f"values, got {len(args)}")
                kwargs = {**dict(zip(names, args, strict=False)), **kwargs}
            try:
                init(self, **kwargs)
            except ValidationError as exc:
                raise parameter_error(exc, error_prefix) from None

        out.__init__ = __init__  # type: ignore[method-assign]
        return out

    return wrap if cls is None else wrap(cls)


class Doc(pydantic.BaseModel):
    """Base of the TOML document models: strict types, unknown keys refused naming the allowed ones."""

    model_config = ConfigDict(strict=True, allow_inf_nan=False, extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, dict):
            allowed = cls.allowed_keys()
            for key in data:
                if key not in allowed:
                    raise ParameterError(*cls.unknown_key(str(key)))
        return data

    @classmethod
    def unknown_key(cls, key: str) -> tuple[str, str]:
        """Where and what to report for an unknown ``key`` (the key, and the allowed keys; tables of
        many keys override it)."""
        return key, f"unknown key; allowed: {', '.join(sorted(cls.allowed_keys()))}"

    @classmethod
    def allowed_keys(cls) -> tuple[str, ...]:
        """The keys a table of this model may hold (its aliases where given)."""
        return tuple(f.alias or name for name, f in cls.model_fields.items())

    def given(self) -> dict[str, Any]:
        """The keys the file set (not the defaults), with their validated values."""
        return {k: getattr(self, k) for k in self.model_fields_set}


def whole_multiple(value: float, period: float, tol: float = 1e-9) -> int | None:
    """``n`` if ``value`` is ``n`` whole periods (relative tolerance ``tol``), else None."""
    n = round(value / period)
    return n if abs(n * period - value) <= tol * max(1.0, abs(value)) else None


# --- ValidationError -> ParameterError -------------------------------------------------------------

def _kind(value: Any) -> str:
    return {bool: "a boolean", str: "a string", int: "an integer", float: "a number", dict: "a table",
            list: "an array"}.get(type(value), type(value).__name__)


def _got(err: dict[str, Any]) -> str:
    value = err.get("input")
    return f"got {_kind(value)} {value!r}" if not isinstance(value, dict) else "got a table"


_MESSAGES: dict[str, Callable[[dict[str, Any]], str]] = {
    "float_type": lambda e: f"must be a number, {_got(e)}",
    "float_parsing": lambda e: f"must be a number, {_got(e)}",
    "finite_number": lambda e: f"must be finite, got {e.get('input')!r}",
    "int_type": lambda e: f"must be an integer, {_got(e)}",
    "int_from_float": lambda e: f"must be an integer, {_got(e)}",
    "string_type": lambda e: f"must be a string, {_got(e)}",
    "bool_type": lambda e: f"must be true or false, {_got(e)}",
    "dict_type": lambda e: f"must be a table, {_got(e)}",
    "model_type": lambda e: f"must be a table, {_got(e)}",
    "model_attributes_type": lambda e: f"must be a table, {_got(e)}",
    "dataclass_type": lambda e: f"must be a table, {_got(e)}",
    "list_type": lambda e: f"must be an array, {_got(e)}",
    "tuple_type": lambda e: f"must be an array, {_got(e)}",
    "literal_error": lambda e: "must be one of " + e["ctx"]["expected"].replace(" or ", ", ").replace(
        "'", "") + f", got {e.get('input')!r}",
    "too_short": lambda e: "must not be empty" if e["ctx"]["min_length"] == 1 else
                           f"must have at least {e['ctx']['min_length']} entries, got "
                           f"{e['ctx']['actual_length']}",
    "too_long": lambda e: f"must have at most {e['ctx']['max_length']} entries, got "
                          f"{e['ctx']['actual_length']}",
    "missing": lambda e: "missing",
    "missing_argument": lambda e: "missing",
    "extra_forbidden": lambda e: "unknown key",
    "unexpected_keyword_argument": lambda e: "unknown parameter",
    "unexpected_positional_argument": lambda e: "too many positional arguments",
    "frozen_instance": lambda e: "is read-only",
}


def _path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and not part.startswith("#"):  # '#...': a union branch tag
            out += f".{part}" if out else part
    return out


def in_file(source: str, error: type, build: Callable[[], Any], prefix: str = "") -> Any:
    """``build()``, with any validation error re-raised as ``error(source, key, message)``.

    ``error`` is a file error class (``PlantFileError``, ``SpecError``...) taking the file, the key
    (``prefix`` + the located field) and the message.
    """
    try:
        return build()
    except ValidationError as exc:
        err = parameter_error(exc, prefix)
    except ParameterError as exc:
        err = located(exc, prefix)
    raise error(source, err.field, err.message) from None


def parameter_error(exc: ValidationError, prefix: str = "") -> ParameterError:
    """The first error of ``exc`` as a :class:`ParameterError` at ``prefix + <TOML path>``."""
    err = exc.errors(include_url=False)[0]
    path = _path(err["loc"])
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, ParameterError):  # a rule that names its own field (cross-field rules)
        path = f"{path}.{inner.field}" if path and inner.field else path or inner.field
        message = inner.message
    elif err["type"] in _MESSAGES:
        message = _MESSAGES[err["type"]](err)
    else:
        message = err["msg"].removeprefix("Value error, ")
    return ParameterError(f"{prefix}{path}", message)
