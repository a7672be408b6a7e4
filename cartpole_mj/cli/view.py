"""``cartpole-mj view FILE.rrd``: open a recording in the rerun viewer (the ``rerun`` binary of rerun-sdk).

``--web`` serves rerun's web viewer instead (for a headless machine looked at from a laptop): it prints
the URL and serves until Ctrl-C (without the recordings' full-rate entities unless ``--web-full``),
on loopback unless ``--bind`` names another address (reach a loopback
server through an SSH tunnel: ``ssh -L 9090:localhost:9090 -L 9876:localhost:9876 HOST``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from cartpole_mj.viz.web import WebViewer

__all__ = ["add_web_options", "register", "serve_from_args", "viewer_command", "wait_until_interrupted"]


def viewer_command(files: list[Path]) -> list[str]:
    """The command line that opens ``files`` in the viewer shipped with rerun-sdk."""
    from cartpole_mj.viz.web import viewer_executable

    return [viewer_executable(), *map(str, files)]


def add_web_options(p: argparse.ArgumentParser, what: str) -> None:
    """``--web``, ``--bind``, ``--web-port``, ``--grpc-port`` (also used by ``run``)."""
    from cartpole_mj.viz.web import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, LOOPBACK

    p.add_argument("--web", action="store_true",
                   help=f"serve rerun's web viewer with {what}, print its URL and serve until Ctrl-C")
    p.add_argument("--bind", default=LOOPBACK, metavar="ADDRESS",
                   help=f"address the web viewer listens on (default {LOOPBACK}: this machine only; "
                   "0.0.0.0 for every interface -- the viewer has no authentication)")
    p.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT, metavar="PORT",
                   help=f"HTTP port of the viewer page (default {DEFAULT_WEB_PORT}; 0 picks a free one)")
    p.add_argument("--grpc-port", type=int, default=DEFAULT_GRPC_PORT, metavar="PORT",
                   help=f"gRPC port of the data (default {DEFAULT_GRPC_PORT}; 0 picks a free one)")


def serve_from_args(args: argparse.Namespace, files: list[Path], out: TextIO | None = None) -> WebViewer:
    """Start the web viewer of ``add_web_options`` and print its URL on ``out`` (stdout); a bad
    option is a :class:`UsageError`. Recordings are sent without their full-rate entities (the
    default blueprint draws their display envelope) unless ``args.web_full``."""
    from cartpole_mj.cli import UsageError
    from cartpole_mj.viz.rerun_log import FULL_RATE_ENTITIES
    from cartpole_mj.viz.web import WebViewerError, serve_web

    for option, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
        if not 0 <= port <= 65535:
            raise UsageError(f"{option}: {port} is not a TCP port (0..65535)")
    try:
        drop = () if getattr(args, "web_full", False) else [f"/{e}" for e in FULL_RATE_ENTITIES]
        viewer = serve_web(files, bind=args.bind, web_port=args.web_port, grpc_port=args.grpc_port,
                           drop_entities=drop)
    except WebViewerError as exc:
        raise UsageError(str(exc)) from None
    out = out or sys.stdout
    print(f"rerun web viewer: {viewer.url}", file=out, flush=True)
    if args.bind not in ("127.0.0.1", "::1", "localhost"):
        print(f"  listening on {args.bind} (ports {viewer.web_port} and {viewer.grpc_port}): anyone who "
              "can reach them can see the recording", file=out, flush=True)
    return viewer


def wait_until_interrupted(viewer: WebViewer, out: TextIO | None = None) -> int:
    """Serve until Ctrl-C, SIGTERM or SIGHUP (:mod:`cartpole_mj.core.stopsignals`), then stop the server
    and say so in one line; returns ``128 + signal`` (130 after a plain KeyboardInterrupt), or 1 if
    the server died."""
    from cartpole_mj.core.stopsignals import deferred, exit_code, stop_reason, take_pending

    try:
        print("serving; press Ctrl-C to stop", file=out or sys.stdout, flush=True)
        code = viewer.process.wait()
        print(f"cartpole-mj: the web viewer exited ({code}); log: {viewer.log_path}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        with deferred():  # a second signal does not cut the shutdown short
            viewer.close()
            print(f"cartpole-mj: web viewer stopped: {stop_reason(exc)}", file=sys.stderr, flush=True)
            take_pending()
        return exit_code(exc)
    finally:
        viewer.close()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="open .rrd recordings in the rerun viewer (or serve the web viewer)",
                       description="Open .rrd recordings (cartpole-mj run --rerun, cartpole-mj "
                       "experiment) in the rerun viewer shipped with rerun-sdk, or with --web serve "
                       "them in rerun's web viewer for a browser (a headless machine).")
    p.add_argument("files", nargs="+", type=Path, metavar="FILE.rrd")
    p.add_argument("--print-command", action="store_true",
                   help="print the viewer command instead of starting it")
    add_web_options(p, "the recordings")
    p.add_argument("--web-full", action="store_true",
                   help="send the browser every entity of the recordings, also the full-rate series "
                   "(state, energy, input, storage) that the default layout draws from their display "
                   "envelope; by default they are left out (the file is not changed), which makes the "
                   "first draw faster")
    p.set_defaults(func=_view)


def _view(args: argparse.Namespace) -> int:
    from cartpole_mj.cli import UsageError
    from cartpole_mj.viz.web import has_display

    for f in args.files:
        if f.suffix not in (".rrd", ".rbl"):
            raise UsageError(f"FILE.rrd: {f} is not a .rrd recording")
        if not f.is_file():
            raise UsageError(f"FILE.rrd: {f} does not exist")
    if args.web:
        return wait_until_interrupted(serve_from_args(args, list(args.files)))
    cmd = viewer_command(list(args.files))
    if args.print_command:
        print(" ".join(cmd))
        return 0
    if not has_display():
        raise UsageError("view: no display here (DISPLAY and WAYLAND_DISPLAY are unset); "
                         "serve the web viewer instead: cartpole-mj view --web FILE.rrd")
    return subprocess.call(cmd)
