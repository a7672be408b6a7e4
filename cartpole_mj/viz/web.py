"""Serve rerun's web viewer: a recording file, or a live run, for a browser on another machine.

The ``rerun`` binary of rerun-sdk does the serving (``rerun --serve-web``): one HTTP port for the
viewer page (HTML + Wasm) and one gRPC port for the data (the files given, or whatever an SDK
streams to it). Both bind to ``bind`` -- loopback unless the user asks for another address, since
the viewer has no authentication. A browser opens :attr:`WebViewer.url`; an SDK recording streams
to :attr:`WebViewer.grpc_url`.
"""

from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["LOOPBACK", "NoDisplayError", "WebViewer", "WebViewerError", "display_copies", "free_port",
           "serve_web", "viewer_executable"]

LOOPBACK = "127.0.0.1"
DEFAULT_WEB_PORT = 9090
"""rerun's defaults: the page on 9090, the data on 9876."""
DEFAULT_GRPC_PORT = 9876


class WebViewerError(RuntimeError):
    """The web viewer could not be started (port taken, bad address, server exited)."""


def free_port(bind: str = LOOPBACK, exclude: Collection[int] = ()) -> int:
    """A TCP port that is free on ``bind`` right now and not in ``exclude`` (ports already chosen for
    another server of the same call: the OS may hand out a port that was just released)."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    for _ in range(64):
        with socket.socket(family) as s:
            s.bind((bind, 0))
            port = int(s.getsockname()[1])
        if port not in exclude:
            return port
    raise OSError(errno.EADDRINUSE, "no free port outside the ones already chosen")


def _check_port(bind: str, port: int, option: str) -> None:
    """Refuse ``port`` if a server could not listen on it now. The check binds as the servers do, with
    ``SO_REUSEADDR``: connections of a viewer stopped a moment ago (TIME-WAIT) do not block the port,
    a live listener does."""
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((bind, port))
        except OSError as exc:
            raise WebViewerError(f"{option}: cannot listen on {bind}:{port} ({exc.strerror})") from None


def _public_host(bind: str) -> str:
    """The host name to print: the bind address itself, or this machine's name for a wildcard."""
    if bind in ("0.0.0.0", "::", ""):
        return socket.getfqdn()
    return f"[{bind}]" if ":" in bind else bind


@dataclass
class WebViewer:
    """A running ``rerun --serve-web`` process (a context manager; :meth:`close` ends it).

    Attributes
    ----------
    bind : address both ports listen on.
    web_port, grpc_port : the page's HTTP port and the data's gRPC port.
    host : host name in the printed URLs.
    """

    bind: str
    web_port: int
    grpc_port: int
    host: str
    process: subprocess.Popen = field(repr=False)
    log_path: Path = field(repr=False)
    served: list[Path] = field(default_factory=list, repr=False)
    """The files the server sends (display copies when entities were dropped)."""
    _tmp: tempfile.TemporaryDirectory | None = field(default=None, repr=False)

    @property
    def grpc_url(self) -> str:
        """Where an SDK streams (``rerun+http://host:port/proxy``)."""
        return f"rerun+http://{self.host}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The page to open in a browser: the viewer, connected to the data."""
        return f"http://{self.host}:{self.web_port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"

    def local_url(self) -> str:
        """:attr:`url` through loopback (for a browser on this machine, e.g. the tests)."""
        local = LOOPBACK if self.bind in ("0.0.0.0", "", LOOPBACK) else self.host
        grpc = f"rerun+http://{local}:{self.grpc_port}/proxy"
        return f"http://{local}:{self.web_port}/?url={urllib.parse.quote(grpc, safe='')}"

    def running(self) -> bool:
        return self.process.poll() is None

    def close(self) -> None:
        """End the server (its whole process group: the ``rerun`` launcher starts a child) and
        remove the display copies."""
        self._end()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def _end(self) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(10)
            except ProcessLookupError:
                pass

    def __enter__(self) -> WebViewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _wait_ready(viewer: WebViewer, timeout: float) -> None:
    import urllib.request  # here: the command line builds its parser from this module's constants

    local = LOOPBACK if viewer.bind in ("0.0.0.0", "") else ("::1" if viewer.bind == "::" else viewer.bind)
    host = f"[{local}]" if ":" in local else local
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if not viewer.running():
            log = viewer.log_path.read_text(errors="replace").strip().splitlines()
            raise WebViewerError("the rerun web viewer exited: " + (log[-1] if log else "no output"))
        try:
            urllib.request.urlopen(f"http://{host}:{viewer.web_port}/", timeout=1).close()
            with socket.create_connection((local, viewer.grpc_port), timeout=1):
                return
        except OSError:
            time.sleep(0.2)
    viewer.close()
    raise WebViewerError(f"the rerun web viewer did not come up within {timeout:.0f} s "
                         f"(log: {viewer.log_path})")


def display_copies(files: Sequence[str | Path], drop_entities: Sequence[str],
                   directory: str | Path) -> list[Path]:
    """Copies of ``files`` in ``directory`` without the entities ``drop_entities`` (and their
    children), made by ``rerun rrd filter --drop-entity``; the blueprint and every other entity are
    kept as they are. ``.rbl`` files are not copied."""
    out = []
    for i, f in enumerate(map(Path, files)):
        if f.suffix != ".rrd" or not drop_entities:
            out.append(f)
            continue
        target = Path(directory) / f"{i:03d}-{f.name}"
        drops = [a for e in drop_entities for a in ("--drop-entity", e)]
        cmd = [viewer_executable(), "rrd", "filter", *drops, str(f), "-o", str(target)]
        done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                              stdin=subprocess.DEVNULL)
        if done.returncode != 0 or not target.is_file():
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise WebViewerError(f"FILE.rrd: cannot prepare {f} for the web viewer ({last})")
        out.append(target)
    return out


def serve_web(files: Sequence[str | Path] = (), *, bind: str = LOOPBACK, web_port: int | None = None,
              grpc_port: int | None = None, timeout: float = 30.0,
              memory_limit: str = "25%", drop_entities: Sequence[str] = ()) -> WebViewer:
    """Start ``rerun --serve-web`` and wait until both ports answer.

    Parameters
    ----------
    files : sequence of path
        ``.rrd``/``.rbl`` files to serve; none for a live run (an SDK streams to ``grpc_url``).
    bind : str
        Address to listen on (loopback by default; ``0.0.0.0`` for every interface).
    web_port, grpc_port : int, optional
        Ports of the page and the data (rerun's 9090 and 9876 by default; 0 picks free ports).
    timeout : float
        Seconds to wait for the server.
    memory_limit : str
        ``--server-memory-limit``: the server buffers everything for late-joining browsers.
    drop_entities : sequence of str
        Entity paths not to send (the server serves copies of ``files`` without them,
        :func:`display_copies`; e.g. the full-rate entities that the default blueprint does not
        draw, :data:`cartpole_mj.viz.rerun_log.FULL_RATE_ENTITIES`). The files are not changed.

    Raises
    ------
    WebViewerError
        A port is taken, the address is not local, or the server did not start.
    """

    ports: dict[str, int] = {}
    asked = (("--web-port", web_port, DEFAULT_WEB_PORT), ("--grpc-port", grpc_port, DEFAULT_GRPC_PORT))
    fixed = {default if port is None else port for _, port, default in asked} - {0}
    for option, port, default in asked:
        try:  # port 0: a free port that is not the other server's
            chosen = default if port is None else (free_port(bind, fixed | set(ports.values())) if port == 0
                                                   else port)
        except OSError as exc:
            raise WebViewerError(f"--bind: cannot listen on {bind} ({exc.strerror})") from None
        _check_port(bind, chosen, option)
        ports[option] = chosen
    if ports["--web-port"] == ports["--grpc-port"]:
        raise WebViewerError("--grpc-port: must differ from --web-port")
    tmp = tempfile.TemporaryDirectory(prefix="cartpole_mj_web_") if drop_entities and files else None
    try:
        served = display_copies(files, drop_entities, tmp.name) if tmp is not None else list(map(Path, files))
    except BaseException:
        if tmp is not None:
            tmp.cleanup()
        raise
    log = tempfile.NamedTemporaryFile(prefix="cartpole_mj_web_", suffix=".log", delete=False)  # noqa: SIM115
    cmd = [viewer_executable(), "--serve-web", "--bind", bind, "--web-viewer-port", str(ports["--web-port"]),
           "--port", str(ports["--grpc-port"]), "--server-memory-limit", memory_limit,
           *map(str, served)]
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    log.close()
    viewer = WebViewer(bind=bind, web_port=ports["--web-port"], grpc_port=ports["--grpc-port"],
                       host=_public_host(bind), process=proc, log_path=Path(log.name), served=served,
                       _tmp=tmp)
    try:
        _wait_ready(viewer, timeout)
    except BaseException:  # a stop signal while it starts: no server left behind
        viewer.close()
        raise
    return viewer


def has_display() -> bool:
    """Whether a native window can open here (X11/Wayland on Linux; always on macOS/Windows)."""
    import sys

    if sys.platform.startswith(("darwin", "win")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_executable() -> str:
    """Path of the rerun viewer shipped with rerun-sdk (``rerun_cli``), else ``rerun`` on ``PATH``."""
    import shutil
    import sys

    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.is_file():
            return str(exe)
    except ImportError:  # pragma: no cover - rerun-sdk always ships rerun_cli
        pass
    sibling = Path(sys.executable).with_name("rerun")
    if sibling.is_file():
        return str(sibling)
    return shutil.which("rerun") or "rerun"


class NoDisplayError(RuntimeError):
    """``spawn=True`` on a machine without a display: the native viewer cannot open a window."""
