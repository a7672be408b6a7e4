"""``cartpole-mj view FILE.rrd``: open a recording in the rerun viewer (the ``rerun`` binary of rerun-sdk)."""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

__all__ = ["register", "viewer_command"]


def viewer_command(files: list[Path]) -> list[str]:
    """The command line that opens ``files`` in the viewer shipped with rerun-sdk."""
    from ..viz.rerun_log import viewer_executable

    return [viewer_executable(), *map(str, files)]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="open .rrd recordings in the rerun viewer",
                       description="Open .rrd recordings (cartpole-mj run --rerun, cartpole-mj "
                       "experiment) in the rerun viewer shipped with rerun-sdk.")
    p.add_argument("files", nargs="+", type=Path, metavar="FILE.rrd")
    p.add_argument("--print-command", action="store_true",
                   help="print the viewer command instead of starting it")
    p.set_defaults(func=_view)


def _view(args: argparse.Namespace) -> int:
    from . import UsageError

    for f in args.files:
        if f.suffix != ".rrd":
            raise UsageError(f"FILE.rrd: {f} is not a .rrd recording")
        if not f.is_file():
            raise UsageError(f"FILE.rrd: {f} does not exist")
    cmd = viewer_command(list(args.files))
    if args.print_command:
        print(" ".join(cmd))
        return 0
    return subprocess.call(cmd)
