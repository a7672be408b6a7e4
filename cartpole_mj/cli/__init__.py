"""``cartpole-mj`` command line: a thin layer over the library.

Each subcommand lives in its own module ``cartpole_mj.cli.<name>`` with a ``register(subparsers)``
function; :data:`SUBCOMMANDS` lists them. Every input error (a bad parameter, config key or schedule)
ends as one line ``cartpole-mj: error: <field>: <reason>`` on stderr and exit code 2, before anything
is written. A reader that closes stdout early (``cartpole-mj run --json | head -c 10``) ends the
command quietly with :data:`EXIT_BROKEN_PIPE`. SIGINT, SIGTERM and SIGHUP end every subcommand the
same way (:mod:`cartpole_mj.core.stopsignals`): as Ctrl-C, one line, exit ``128 + signal``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from cartpole_mj.core.stopsignals import exit_code, stop_reason, stop_signals
from cartpole_mj.design.errors import DesignError
from cartpole_mj.schema.errors import ParameterError

__all__ = ["SUBCOMMANDS", "UsageError", "build_parser", "main"]

SUBCOMMANDS: tuple[str, ...] = ("run", "design", "bench", "experiment", "view", "sweep", "dmc", "basin",
                                "emulate", "rig", "replay", "identify", "excite", "calibrate")


class UsageError(ValueError):
    """Bad command-line or config input; the message names the field."""


INPUT_ERRORS = (ParameterError, DesignError, UsageError)
EXIT_BROKEN_PIPE = 141
"""Exit status when stdout's reader closed the pipe early (128 + SIGPIPE, as a shell reports it)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    parser = _Parser(prog="cartpole-mj", description="cartpole-mj: energy-based cart-pole control on "
                     "MuJoCo, the ideal SNF and a real rig (thesis Fig. 4.11 / 6.8).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


FLAG_OF_FIELD = {"m_c": "--mc", "m_p": "--mp", "Ebar_star": "--target-energy", "x_ref": "--x-ref",
                 "control_period": "--control-period", "theta0": "--theta0", "theta_dot0": "--theta-dot0",
                 "duration": "--duration", "timestep": "--timestep", "kv": "--kv", "r1": "--r1", "r2": "--r2",
                 "kc": "--kc", "scheme": "--scheme", "stabilizer": "--stabilizer", "mode": "--mode",
                 "velocity_limit": "--velocity-limit", "acceleration_limit": "--acceleration-limit",
                 "track_half_length": "--track-half-length", "l": "--l", "g": "--g",
                 "rt_priority": "--rt-priority", "stale_periods": "--stale-periods",
                 "soft_margin": "--soft-margin", "theta_per_count": "--encoder-scale",
                 "x_per_count": "--encoder-scale", "theta_offset": "--encoder-scale",
                 "x_offset": "--encoder-scale", "port": "--port", "watchdog": "--watchdog",
                 "idle_timeout": "--idle-timeout", "spin": "--spin", "drop": "--drop",
                 "duplicate": "--duplicate", "reorder": "--reorder", "corrupt": "--corrupt",
                 "direction": "--fault-direction", "seeds": "--seeds", "candidates": "--candidates",
                 "task": "--task", "window": "--window", "command_log": "--log-commands", "mjcf": "--mjcf"}
"""Command-line option of each parameter field, so errors name what the user typed
(``--encoder-scale (theta_per_count): must not be 0``, never a bare internal field name)."""


def _message(exc: Exception) -> str:
    """One line: the option (and field) and the reason; multi-line library messages are folded."""
    text = " ".join(str(exc).split())
    field = getattr(exc, "field", None)
    flag = FLAG_OF_FIELD.get(field) if field else None
    if flag is not None and text.startswith(f"{field}: "):
        text = f"{flag} ({field}): {text[len(field) + 2:]}"
    return text


def _is_simulation_error(exc: BaseException) -> bool:
    """Whether ``exc`` is a :class:`~cartpole_mj.compose.simulate.SimulationError` (a plant that became
    invalid), without importing the composition layer (and the design code) to find out: a command
    that raised one has loaded it."""
    module = sys.modules.get("cartpole_mj.compose.simulate")
    return module is not None and isinstance(exc, module.SimulationError)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cartpole-mj`` console script."""
    from cartpole_mj.schema.files import OutputError

    parser = build_parser()
    if not (sys.argv[1:] if argv is None else list(argv)):
        parser.print_help(sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        with stop_signals():  # SIGINT, SIGTERM and SIGHUP all end a command as Ctrl-C does
            code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's final flush
        return code
    except BrokenPipeError:
        # the reader went away (`... --json | head -c 10`): not an error of ours, and no traceback.
        # Point stdout at /dev/null so the interpreter's final flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE
    except OutputError as exc:  # a full disk, an unwritable path: nothing was half-written
        print(f"cartpole-mj: error: {exc.strerror or exc}", file=sys.stderr)
        return 1
    except INPUT_ERRORS as exc:
        print(f"cartpole-mj: error: {_message(exc)}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        if not _is_simulation_error(exc):
            raise
        print(f"cartpole-mj: error: {_message(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM / SIGHUP (stopsignals.StopSignal)
        print(f"cartpole-mj: {stop_reason(exc)}", file=sys.stderr)
        return exit_code(exc)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
