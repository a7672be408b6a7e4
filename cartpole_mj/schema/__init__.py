"""One validation schema for every input of cartpole-mj, built on pydantic v2.

A range, a type or a cross-field rule is written once, here, and applies everywhere a value can come
from: the library (:class:`PlantParams`, :class:`~cartpole_mj.compose.simulate.RunConfig`...), the CLI
options,
the experiment configs (:mod:`cartpole_mj.experiment.config`), the sweep specs
(:mod:`cartpole_mj.sweep.spec`) and the plant file (:mod:`.plant_file`).

* :mod:`.core` - :class:`ParameterError`, the field constraint :class:`Range` and the float type
  :func:`Num`, the :func:`record` dataclass decorator, the error translator.
* :mod:`.params` - the parameter records (plant, nominal pendulum, gains, selector, sensors,
  impulse) and the run rules (:func:`check_run`: control period a multiple of the timestep,
  duration of at least one period, initial state inside the limits, reference inside the track).
* :mod:`.documents` - the TOML document models: experiment configs and sweep specs.
* :mod:`.plant_file` - the plant file: ``[plant]`` with the :class:`PlantParams` fields.

Why pydantic and not msgspec: both are well kept and fast, but pydantic gives what validation of
hand-written files needs and msgspec does not: (1) errors located at the field (``loc`` paths such
as ``variants[1].plant.r1``) with our own messages (``PydanticCustomError``), (2) cross-field rules as
model validators next to the fields (``theta_exit > theta_enter``, the control period a whole
multiple of the timestep), which msgspec leaves to ``__post_init__`` code, and (3) strict types that
fit TOML (ints accepted as floats, booleans and strings never taken for numbers, NaN/inf refused),
on dataclasses that stay ordinary frozen dataclasses for the rest of the code.
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cartpole_mj.schema.core import (
        Doc,
        Num,
        Range,
        Size,
        Str,
        in_file,
        parameter_error,
        record,
        whole_multiple,
    )
    from cartpole_mj.schema.errors import ParameterError, located
    from cartpole_mj.schema.limits import MAX_DURATION
    from cartpole_mj.schema.params import (
        PLANT_KINDS,
        RUN_MODES,
        THESIS_G,
        THESIS_L,
        THESIS_R1,
        VELOCITY_MODES,
        Count,
        EnergyPumpingGains,
        Finite,
        Impulse,
        NonNeg,
        Physical,
        PIDPBCGains,
        PlantParams,
        Positive,
        SelectorThresholds,
        SensorSpec,
        SwingUpGains,
        check_run,
        delay_periods,
        field_names,
        field_unit,
    )
    from cartpole_mj.schema.plant_file import PlantFileError, load_plant_file, read_toml, save_plant_file

_LIGHT = {"ParameterError": "errors", "located": "errors", "MAX_DURATION": "limits"}
"""Names served without pydantic (:mod:`.errors`, :mod:`.limits`)."""
_CORE = ("Doc", "Num", "Range", "Size", "Str", "in_file", "parameter_error", "record", "whole_multiple")
_PLANT_FILE = ("PlantFileError", "load_plant_file", "read_toml", "save_plant_file")


def __getattr__(name: str) -> Any:
    """Load a name's submodule on first use (PEP 562): ``from cartpole_mj.schema import
    ParameterError`` or ``MAX_DURATION`` imports neither pydantic nor the records (issue 25: the
    command line starts in < 0.5 s); every other name loads :mod:`.params` (and pydantic) as before."""
    import importlib

    if name in _LIGHT:
        module = _LIGHT[name]
    elif name in _CORE:
        module = "core"
    elif name in _PLANT_FILE:
        module = "plant_file"
    elif name in __all__:
        module = "params"
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


__all__ = [
    "MAX_DURATION",
    "PLANT_KINDS",
    "RUN_MODES",
    "THESIS_G",
    "THESIS_L",
    "THESIS_R1",
    "VELOCITY_MODES",
    "Count",
    "Doc",
    "EnergyPumpingGains",
    "Finite",
    "Impulse",
    "NonNeg",
    "Num",
    "PIDPBCGains",
    "ParameterError",
    "Physical",
    "PlantFileError",
    "PlantParams",
    "Positive",
    "Range",
    "SelectorThresholds",
    "SensorSpec",
    "Size",
    "Str",
    "SwingUpGains",
    "check_run",
    "delay_periods",
    "field_names",
    "field_unit",
    "in_file",
    "load_plant_file",
    "located",
    "parameter_error",
    "read_toml",
    "record",
    "save_plant_file",
    "whole_multiple",
]
