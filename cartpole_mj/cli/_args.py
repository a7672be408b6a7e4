"""Argument types shared by the subcommands: every number is checked to be finite."""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["MAX_SEED", "bounded_float", "bounded_int", "finite_float", "nonnegative_float", "positive_float"]

MAX_SEED = 2**32 - 1
"""Largest seed (numpy's legacy seeds, the DMC suite's)."""
MAX_WORKERS = 1024
"""Most local worker processes (``sweep --workers``)."""
MAX_SEQ = 2**32 - 1
"""Largest sequence number of the rig wire format (``uint32``)."""
MAX_TIMEOUT = 3600.0
"""Largest timeout or wait option [s] (a longer one is no timeout at all; Python's own limits overflow
far above it: ``rig --stale-periods 1e12`` ended in ``OverflowError`` at t = 0)."""


def finite_float(text: str) -> float:
    """A finite float (rejects nan / inf)."""
    try:
        value = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def bounded_float(lo: float, hi: float, lo_open: bool = False, what: str = ""):
    """An argparse type: a finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""

    def parse(text: str) -> float:
        value = finite_float(text)
        if value < lo or (lo_open and value == lo) or value > hi:
            span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"must be in {span}{what}, got {text!r}")
        return value

    return parse


def bounded_int(lo: int, hi: int | None = None, what: str = ""):
    """An argparse type: an integer in ``[lo, hi]`` (``hi`` None: no upper bound)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from exc
        if value < lo or (hi is not None and value > hi):
            span = f">= {lo}" if hi is None else f"in {lo}..{hi}"
            raise argparse.ArgumentTypeError(f"must be {span}{what}, got {text!r}")
        return value

    return parse


def _writable_dir(directory: Path) -> bool:
    """Whether a file can really be created in ``directory`` (a probe: permission bits lie to root)."""
    try:
        with tempfile.TemporaryFile(dir=directory):
            return True
    except OSError:
        return False


def _creatable(path: Path) -> Path | None:
    """The nearest existing ancestor of ``path`` if files can be created in it, else None."""
    parent = path.parent if not path.exists() else path
    while not parent.exists():
        parent = parent.parent
    if parent.is_dir() and _writable_dir(parent):
        return parent
    return None


def check_output_dir(path: Path | None, option: str) -> None:
    """Fail before any work if ``path`` cannot be (or is not) a writable directory."""
    from cartpole_mj.cli import UsageError

    if path is None:
        return
    if path.exists():
        if not path.is_dir():
            raise UsageError(f"{option}: {path} exists and is not a directory")
        if not _writable_dir(path):
            raise UsageError(f"{option}: directory {path} is not writable")
        return
    if _creatable(path) is None:
        raise UsageError(f"{option}: cannot create directory {path}")


def check_output_file(path: Path | None, option: str, suffix: str | None = None,
                      create_parent: bool = False) -> None:
    """Fail before any work if the file ``path`` cannot be written.

    Its directory must exist, unless ``create_parent`` (the command creates it before writing).
    """
    from cartpole_mj.cli import UsageError

    if path is None:
        return
    if suffix is not None and path.suffix != suffix:
        raise UsageError(f"{option}: {path} must end in {suffix}")
    if path.is_dir():
        raise UsageError(f"{option}: {path} is a directory")
    if create_parent and not path.parent.exists():
        if _creatable(path.parent) is None:
            raise UsageError(f"{option}: cannot create directory {path.parent}")
        return
    if not path.parent.is_dir():
        what = "is not a directory" if path.parent.exists() else "does not exist"
        raise UsageError(f"{option}: cannot write {path}: {path.parent} {what}")
    if not _writable_dir(path.parent) or (path.exists() and not os.access(path, os.W_OK)):
        raise UsageError(f"{option}: cannot write {path}")


def positive_float(text: str) -> float:
    """A finite float > 0."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite float >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


# --- options shared by every command that runs a scheme (run, rig, emulate, ...) -------------------

def add_plant_options(p: argparse.ArgumentParser) -> None:
    """Plant parameters (applied to the MuJoCo model through MjSpec; the gains stay nominal)."""
    g = p.add_argument_group("plant (MuJoCo model; see PlantParams)",
                             "--plant-file gives every plant parameter; the options below override "
                             "the file's values (and the defaults) one by one")
    g.add_argument("--plant-file", type=Path, default=None, metavar="FILE",
                   help="plant file: a TOML [plant] table of PlantParams fields (docs/notes/schema.md); "
                   "explicit plant options override its values")
    g.add_argument("--r1", type=nonnegative_float,
                   help="joint friction r1 (plant and design), default 0.0276")
    g.add_argument("--r2", type=nonnegative_float, help="rail viscous damping [N s/m], default 0")
    g.add_argument("--mc", type=finite_float, help="cart mass [kg], default 1.0")
    g.add_argument("--mp", type=finite_float, help="pendulum mass [kg], default 0.2")
    g.add_argument("--kv", type=finite_float, help="velocity-loop gain [N s/m], default 325")
    g.add_argument("--timestep", type=finite_float, help="physics timestep [s], default 0.001")


def add_design_option(p: argparse.ArgumentParser, what: str = "the gains, basin and swing-up plan") -> None:
    """``--design plant|nominal``: the design source (:attr:`RunConfig.design_source`), on the commands
    that design something (run, rig, basin)."""
    p.add_argument("--design", choices=("plant", "nominal"), default=None,
                   help=f"design source of {what}: plant = the plant's own parameters (the plant file / "
                   "options; default), nominal = the thesis's nominal pendulum with the plant's limits "
                   "and track (RunConfig.design_source)")


def plant_params_from(args: argparse.Namespace):
    """:class:`PlantParams` from ``--plant-file`` and the plant options (validated; errors name the
    option, or the plant file and its key)."""
    import dataclasses

    from cartpole_mj.core.params import PlantParams
    from cartpole_mj.schema import load_plant_file

    mapping = {"r1": "r1", "r2": "r2", "mc": "m_c", "mp": "m_p", "kv": "kv", "timestep": "timestep"}
    changes = {field: getattr(args, opt) for opt, field in mapping.items()
               if getattr(args, opt, None) is not None}
    path = getattr(args, "plant_file", None)
    base = load_plant_file(path) if path is not None else PlantParams()
    return dataclasses.replace(base, **changes) if changes else base


def add_scheme_options(p: argparse.ArgumentParser) -> None:
    """Scheme, stabiliser, target energy, reference, duration."""
    g = p.add_argument_group("control scheme")
    g.add_argument("--scheme", default="explicit", help="explicit (Fig. 4.11) or implicit (Fig. 6.8)")
    g.add_argument("--stabilizer", default=None,
                   help="pid-pbc | lqr | ida-pbc (default: the scheme's thesis stabiliser)")
    g.add_argument("--mode", default="full", help="full (selector) | swingup | stabilizer (one law only)")
    g.add_argument("--target-energy", type=finite_float, default=None, help="Ebar* (default 1.44)")
    g.add_argument("--kc", type=finite_float, default=None,
                   help="kc of the new energy (4.5), must be > 1 (default 2)")
    g.add_argument("--x-ref", default="0", help="x_c* schedule 'T:X,T:X,...', e.g. '0:0.5,5:-0.5,10:0'")
    g.add_argument("--duration", type=positive_float, default=30.0, help="seconds (default 30)")
    g.add_argument("--control-period", type=positive_float, default=0.001, help="Ts [s] (default 0.001)")
    g.add_argument("--theta0", type=finite_float, default=None, help="initial theta [rad] (default pi)")
    g.add_argument("--theta-dot0", type=finite_float, default=None,
                   help="initial theta_dot [rad/s] (default pi/180)")


def run_config_from(args: argparse.Namespace):
    """:class:`RunConfig` from the plant and scheme options (validated)."""
    from cartpole_mj.compose.simulate import THESIS_X0, RunConfig
    from cartpole_mj.core.params import SwingUpGains
    from cartpole_mj.core.reference import parse_schedule

    params = plant_params_from(args)
    gains = {}
    if args.target_energy is not None:
        gains["Ebar_star"] = args.target_energy
    if getattr(args, "kc", None) is not None:
        gains["kc"] = args.kc
    swingup = SwingUpGains(**gains)
    x0 = THESIS_X0
    if args.theta0 is not None:
        x0 = x0._replace(theta=args.theta0)
    if args.theta_dot0 is not None:
        x0 = x0._replace(theta_dot=args.theta_dot0)
    return RunConfig(scheme=args.scheme, stabilizer=args.stabilizer, mode=args.mode,
                     plant=getattr(args, "plant", "mujoco"), plant_params=params, swingup=swingup,
                     x0=x0, duration=args.duration, control_period=args.control_period,
                     x_ref=parse_schedule(args.x_ref), robust=getattr(args, "robust", False),
                     swingup_law=getattr(args, "swingup", None) or "thesis",
                     design_source=getattr(args, "design", None))


def add_robust_option(p: argparse.ArgumentParser) -> None:
    """``--robust``: the robust preset (basin selector + adaptive-target swing-up, issue 10)."""
    p.add_argument("--robust", action="store_true",
                   help="robust scheme: basin selector (certified level of the stabiliser's region "
                   "of attraction) + swing-up with an adaptive target energy; stabiliser LQR unless "
                   "--stabilizer names one; --target-energy and the gates are not used "
                   "(cartpole_mj/compose/robust.py). With --swingup other than thesis it adds nothing: "
                   "those laws always hand over through the basin selector")


def add_swingup_option(p: argparse.ArgumentParser, default: str | None = "thesis", extra: str = "") -> None:
    """``--swingup NAME``: a registered swing-up law (:data:`cartpole_mj.compose.registry.SWINGUP_LAWS`).

    The choices are the built-in laws and, once the registry is loaded, every registered one when the
    parser is built (``--help`` lists them; :func:`cartpole_mj.compose.law_names.swingup_law_help`:
    building the parser does not import the design code).
    """
    from cartpole_mj.compose.law_names import DEFAULT_SWINGUP_LAW, swingup_law_help

    laws = swingup_law_help()
    names = "; ".join(f"{n}: {h}" for n, h in laws.items()).replace("%", "%%")
    p.add_argument("--swingup", choices=tuple(laws), default=default, metavar="NAME",
                   help=f"swing-up law, one of {{{', '.join(laws)}}} "
                   f"(default {default or DEFAULT_SWINGUP_LAW}). "
                   f"{names}. Every law but thesis hands over to the stabiliser (LQR unless --stabilizer "
                   "names one) through the basin selector; --target-energy and the gates apply to "
                   "thesis only" + extra)


LIMIT_OPTIONS = {"velocity_limit": "--velocity-limit", "acceleration_limit": "--acceleration-limit",
                 "track_half_length": "--track-half-length"}
"""The rig limits settable on the command line (``PlantParams`` fields -> option)."""


def add_limit_options(p: argparse.ArgumentParser) -> None:
    """``--velocity-limit``, ``--acceleration-limit``, ``--track-half-length`` (the rig's limits: the
    safety envelope and the emulator take them from ``PlantParams``)."""
    from cartpole_mj.schema.limits import ACCELERATION_LIMIT, TRACK_HALF_LENGTH, VELOCITY_LIMIT

    # PlantParams' defaults, from the schema's light module (no pydantic to build the parser)
    g = p.add_argument_group("rig limits (safety envelope; emulator actuator)")
    g.add_argument("--velocity-limit", type=float, default=None,
                   help=f"|v_bar| limit [m/s] (default {VELOCITY_LIMIT})")
    g.add_argument("--acceleration-limit", type=float, default=None,
                   help=f"|v| and braking limit [m/s^2] (default {ACCELERATION_LIMIT})")
    g.add_argument("--track-half-length", type=float, default=None,
                   help=f"hard end of the track [m] (default {TRACK_HALF_LENGTH})")


def with_limits(params: Any, args: argparse.Namespace) -> Any:
    """``params`` (a ``PlantParams``) with the limit options applied (validated: errors name the field)."""
    import dataclasses

    changes = {f: getattr(args, f) for f in LIMIT_OPTIONS if getattr(args, f, None) is not None}
    return dataclasses.replace(params, **changes) if changes else params
