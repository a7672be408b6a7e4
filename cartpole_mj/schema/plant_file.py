"""The plant file: a TOML ``[plant]`` table of :class:`~.params.PlantParams` fields.

::

    # cartpole-mj plant file (PlantParams, SI units)
    [plant]
    m_c = 1.0                # [kg] cart mass
    kv = 325.0               # [N s/m] velocity-loop gain
    ...

Missing keys keep the default plant's value; every key is checked by the same schema as the CLI
options and the experiment configs, and errors name the file and the key
(``rig.toml: plant.kv: must be in [0.001, 1e+07], got 0.0``). :func:`save_plant_file` writes every
field, in declaration order, with its unit and meaning as a comment; loading what it wrote gives
the same :class:`PlantParams` bit for bit (floats are written with ``repr``).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from cartpole_mj.schema.core import ParameterError, in_file
from cartpole_mj.schema.documents import PlantFileDoc
from cartpole_mj.schema.files import write_text
from cartpole_mj.schema.params import PlantParams, field_unit

__all__ = ["PlantFileError", "load_plant_file", "parse_plant_table", "read_toml", "save_plant_file"]


class PlantFileError(ParameterError):
    """A bad TOML file; ``file`` and ``key`` (``plant.kv``) locate the problem."""

    def __init__(self, file: str | Path, key: str, message: str) -> None:
        super().__init__(f"{file}: {key}", message)
        self.file = str(file)
        self.key = key


def read_toml(path: str | Path, error: type = PlantFileError, name: str | None = None) -> dict[str, Any]:
    """Decode a TOML file; unreadable or malformed files raise ``error(name or path, key, message)``."""
    path = Path(path)
    where = name or str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise error(where, "file", "no such file") from exc
    except UnicodeDecodeError as exc:
        raise error(where, "file", "not UTF-8 text") from exc
    except OSError as exc:
        raise error(where, "file", f"cannot read: {exc.strerror or exc}") from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(where, "syntax", str(exc)) from exc


def parse_plant_table(data: dict[str, Any], file: str | Path = "<plant file>") -> PlantParams:
    """Validate a decoded plant file (``{"plant": {...}}``) into :class:`PlantParams`."""
    doc = in_file(str(file), PlantFileError, lambda: PlantFileDoc.model_validate(data))
    return in_file(str(file), PlantFileError, lambda: PlantParams(**doc.plant.given()), "plant.")


def load_plant_file(path: str | Path) -> PlantParams:
    """Read and validate a plant file; every error names the file and the key."""
    return parse_plant_table(read_toml(path), path)


def save_plant_file(params: PlantParams, path: str | Path, comment: str = "", option: str = "--out") -> Path:
    """Write ``params`` as a plant file (every field, declaration order, units in comments), whole or
    not at all (:func:`cartpole_mj.schema.files.write_text`; a failure is an ``OutputError`` naming
    ``option`` and the file)."""
    lines = ["# cartpole-mj plant file: PlantParams fields in SI units (docs/notes/schema.md)"]
    lines += [f"# {c}" for c in comment.splitlines()]
    lines.append("[plant]")
    for f in fields(PlantParams):
        unit, doc = field_unit(PlantParams, f.name)
        v = getattr(params, f.name)
        value = f"{f.name} = {json.dumps(v) if isinstance(v, str) else repr(float(v))}"
        note = " ".join(p for p in (f"[{unit}]" if unit else "", doc) if p)
        lines.append(f"{value:<32} # {note}" if note else value)
    return write_text(Path(path), "\n".join(lines) + "\n", option)
