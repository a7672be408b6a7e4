"""``cartpole-mj`` command line: a thin layer over the library.

Each subcommand lives in its own module ``cartpole_mj.cli.<name>`` with a ``register(subparsers)``
function; :data:`SUBCOMMANDS` lists them. Every input error (a bad parameter, config key or schedule)
ends as one line ``cartpole-mj: error: <field>: <reason>`` on stderr and exit code 2, before anything
is written.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ..design.errors import DesignError
from ..params import ParameterError

__all__ = ["SUBCOMMANDS", "UsageError", "build_parser", "main"]

SUBCOMMANDS: tuple[str, ...] = ("run", "design", "bench", "experiment", "view", "sweep", "dmc",
                                "emulate", "rig")


class UsageError(ValueError):
    """Bad command-line or config input; the message names the field."""


INPUT_ERRORS = (ParameterError, DesignError, UsageError)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand."""
    parser = _Parser(prog="cartpole-mj", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cartpole-mj`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except INPUT_ERRORS as exc:
        print(f"cartpole-mj: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
