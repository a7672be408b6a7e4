"""A warm interpreter for the suite's ``python -m cartpole_mj.cli`` subprocesses.

A fresh interpreter that runs a command spends ~2.5 s of CPU importing the package, MuJoCo, numpy,
scipy and python-control before the command starts (``experiments/bench_suite.py``: the subprocess
tests are a fifth of the suite's CPU). :func:`Popen` and :func:`run` take the arguments of
:mod:`subprocess`'s; a command ``[sys.executable, "-m", "cartpole_mj.cli", ...]`` is run by a child
forked from a *zygote*: one interpreter per pytest process that imported those modules once (single
threaded, nothing else done). The child is a real process of its own (its own pid: signals, ``kill``,
exit codes and pipes work as for ``subprocess.Popen``), with the requested working directory,
environment, standard streams and argv, and runs the CLI as ``python -m`` does. :func:`python` and
:func:`run_python` do the same for a ``python -c CODE ARGS...`` program, :func:`python_module` for
``python -m MODULE ARGS...`` (opt-in: :func:`Popen` gives
any program but the CLI a fresh interpreter). A ``PYTHONPATH`` that differs from this process's only by
a repeated entry imports the same modules: it is no reason for a fresh interpreter.

What differs from a fresh interpreter, so use it only where that does not matter: the modules are
already imported (a test of what a command imports, of start-up time or of import-time environment
variables needs ``subprocess``); the child's parent is the zygote; ``preexec_fn`` is accepted only as
:func:`tests.doubles.sigint_default` (applied in the child). Anything else (another program, other
keyword arguments, a zygote that could not start) falls back to :mod:`subprocess`, so the result is the
same either way.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["Popen", "python", "python_module", "run", "run_python"]

CLI = (sys.executable, "-m", "cartpole_mj.cli")
PRELOAD = ("cartpole_mj.cli", "cartpole_mj.compose.simulate", "cartpole_mj.rig", "cartpole_mj.design.lqr",
           "cartpole_mj.plant.mujoco_plant", "cartpole_mj.cli.rig")
"""The modules the zygote imports (those the commands the tests run import)."""

_SUPPORTED = {"stdin", "stdout", "stderr", "text", "universal_newlines", "encoding", "errors", "cwd", "env",
              "preexec_fn", "bufsize"}
_IMPORT_TIME_ENV = ("PYTHONPATH", "MUJOCO_GL", "PYOPENGL_PLATFORM", "PYTHONHOME", "PYTHONSAFEPATH")
"""Variables read when the modules are imported: a child whose environment differs there from the
zygote's gets a fresh interpreter."""

_ZYGOTE = r"""
import atexit, importlib, json, os, runpy, signal, socket, sys, threading, traceback
sock = socket.socket(fileno=int(sys.argv[1]))
for name in sys.argv[2:]:
    try:
        importlib.import_module(name)
    except ImportError:
        pass
sock.send(json.dumps({"ready": threading.active_count() == 1}).encode())
children = set()
while True:
    import select
    ready, _, _ = select.select([sock], [], [], 0.02 if children else None)
    for pid in list(children):
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            children.discard(pid)
            sock.send(json.dumps({"exit": pid, "code": os.waitstatus_to_exitcode(status),
                                  "cpu": usage.ru_utime + usage.ru_stime}).encode())
    if not ready:
        continue
    msg, fds, _, _ = socket.recv_fds(sock, 1 << 20, 3)
    if not msg:
        break
    req = json.loads(msg)
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            sock.close()
            for i, fd in enumerate(fds):
                os.dup2(fd, i)
            for fd in set(fds):
                if fd > 2:
                    os.close(fd)
            if req["sigint_default"]:  # sigint_default / stop_signals_default of tests.doubles
                signal.signal(signal.SIGINT, signal.default_int_handler)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                signal.signal(signal.SIGHUP, signal.SIG_DFL)
            os.chdir(req["cwd"])
            os.environ.clear()
            os.environ.update(req["env"])
            sys.argv = ["-c" if req.get("code") is not None else "-m", *req["argv"]]
            atexit._clear()  # the zygote's exit handlers are not the command's
            code = 0
            interrupted = False
            try:
                if req.get("code") is None:
                    runpy.run_module(req.get("module") or "cartpole_mj.cli", run_name="__main__",
                                     alter_sys=True)
                else:  # ``python -c CODE``: a fresh ``__main__``, sys.path[0] "" (the working directory)
                    import types
                    main = types.ModuleType("__main__")
                    main.__builtins__ = __builtins__
                    sys.modules["__main__"] = main
                    exec(compile(req["code"], "<string>", "exec"), main.__dict__)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
                if not isinstance(exc.code, (int, type(None))):
                    print(exc.code, file=sys.stderr)
            except KeyboardInterrupt:  # as python does: the traceback, then death by SIGINT
                traceback.print_exc()
                interrupted = True
            except BaseException:
                code = 1
                traceback.print_exc()
            threading._shutdown()  # the interpreter's exit: non-daemon threads, then atexit
            atexit._run_exitfuncs()
            if interrupted:
                for stream in (sys.stdout, sys.stderr):
                    stream.flush()
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                os.kill(os.getpid(), signal.SIGINT)
        finally:
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except Exception:
                    pass
            os._exit(code)
    for fd in fds:
        os.close(fd)
    children.add(pid)
    sock.send(json.dumps({"pid": pid}).encode())
"""


class _Zygote:
    """The warm interpreter of this process and the thread that reads its messages."""

    def __init__(self) -> None:
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.proc = subprocess.Popen([sys.executable, "-c", _ZYGOTE, str(theirs.fileno()), *PRELOAD],
                                     pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        theirs.close()
        self.sock = mine
        self.ok = bool(json.loads(mine.recv(1 << 16) or b'{"ready": false}').get("ready"))
        self.lock = threading.Lock()
        self.replies: list[int] = []
        self.reply = threading.Condition()
        self.exits: dict[int, int] = {}
        self.child_cpu = 0.0
        self.exited = threading.Condition()
        threading.Thread(target=self._read, daemon=True, name="warm-zygote").start()

    def _read(self) -> None:
        while True:
            try:
                msg = self.sock.recv(1 << 16)
            except OSError:
                msg = b""
            if not msg:
                with self.exited:
                    self.ok = False
                    self.exited.notify_all()
                with self.reply:
                    self.reply.notify_all()
                return
            data = json.loads(msg)
            if "pid" in data:
                with self.reply:
                    self.replies.append(data["pid"])
                    self.reply.notify_all()
            else:
                with self.exited:
                    self.exits[data["exit"]] = data["code"]
                    self.child_cpu += data["cpu"]
                    self.exited.notify_all()

    def spawn(self, request: dict, fds: Sequence[int]) -> int:
        with self.lock:
            socket.send_fds(self.sock, [json.dumps(request).encode()], list(fds))
            with self.reply:
                while not self.replies:
                    if not self.ok:
                        raise OSError("the warm interpreter ended")
                    self.reply.wait()
                return self.replies.pop(0)

    def wait(self, pid: int, timeout: float | None) -> int | None:
        with self.exited:
            self.exited.wait_for(lambda: pid in self.exits or not self.ok, timeout)
            return self.exits.get(pid)

    def close(self) -> None:
        try:
            self.sock.close()
        finally:
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def cpu_seconds() -> float:
    """The CPU time of this process's zygote and of the children it reaped [s] (not in this process's
    ``RUSAGE_CHILDREN`` until the zygote ends: ``experiments/bench_suite.py`` adds it)."""
    z = _zygote
    if z is None or _zygote_pid != os.getpid():
        return 0.0
    try:
        fields = Path(f"/proc/{z.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        own = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        own = 0.0
    return own + z.child_cpu


_zygote: _Zygote | None = None
_zygote_pid: int | None = None
_start = threading.Lock()


def _get_zygote() -> _Zygote | None:
    global _zygote, _zygote_pid
    with _start:
        if _zygote is None or _zygote_pid != os.getpid():
            try:
                _zygote, _zygote_pid = _Zygote(), os.getpid()
            except OSError:
                return None
            atexit.register(_zygote.close)
        return _zygote if _zygote.ok else None


def _warm_args(args: Any, kwargs: dict, code: bool = False) -> list[str] | None:
    """The CLI's arguments if this call can run in the warm interpreter, else ``None`` (``code``: a
    ``python -c CODE ARGS...`` call, whose ``[CODE, *ARGS]`` are returned)."""
    if isinstance(args, (str, bytes)) or not isinstance(args, Sequence):
        return None
    args = [os.fspath(a) for a in args]
    prefix = (sys.executable, "-c") if code else CLI
    if (tuple(args[:len(prefix)]) != prefix or len(args) < len(prefix) + code or set(kwargs) - _SUPPORTED
            or kwargs.get("bufsize", -1) not in (-1, 0, 1)):
        return None
    from tests.doubles import sigint_default, stop_signals_default

    if kwargs.get("preexec_fn") not in (None, sigint_default, stop_signals_default):
        return None
    env = kwargs.get("env")
    if env is not None and not all(_same_at_import(k, env.get(k), os.environ.get(k))
                                   for k in _IMPORT_TIME_ENV):
        return None
    return [str(a) for a in args[len(prefix):]]


def _same_at_import(name: str, a: str | None, b: str | None) -> bool:
    """Whether two values of an import-time variable import the same modules (``PYTHONPATH``: the same
    entries in the same order, a repeated entry counting once)."""
    if name != "PYTHONPATH":
        return a == b

    def entries(v: str | None) -> list[str]:
        return list(dict.fromkeys(e for e in (v or "").split(os.pathsep) if e))

    return entries(a) == entries(b)


class _WarmPopen:
    """The part of :class:`subprocess.Popen`'s interface the tests use, for a child of the zygote."""

    def __init__(self, zygote: _Zygote, args: list[str], cli_args: list[str], **kwargs: Any) -> None:
        self.args = args
        self.returncode: int | None = None
        self._zygote = zygote
        text = bool(kwargs.get("text") or kwargs.get("universal_newlines") or kwargs.get("encoding")
                    or kwargs.get("errors"))
        child: list[int] = []
        to_close: list[int] = []
        self.stdin = self.stdout = self.stderr = None
        for i, name in enumerate(("stdin", "stdout", "stderr")):
            spec = kwargs.get(name)
            if spec == subprocess.PIPE:
                r, w = os.pipe()
                mine, theirs = (w, r) if i == 0 else (r, w)
                stream: Any = os.fdopen(mine, "wb" if i == 0 else "rb")
                if text:
                    stream = io.TextIOWrapper(stream, encoding=kwargs.get("encoding") or "utf-8",
                                              errors=kwargs.get("errors") or "strict",
                                              write_through=i == 0, line_buffering=i == 0)
                setattr(self, name, stream)
                child.append(theirs)
                to_close.append(theirs)
            elif spec == subprocess.STDOUT and i == 2:
                child.append(child[1])
            elif spec == subprocess.DEVNULL:
                fd = os.open(os.devnull, os.O_RDWR)
                child.append(fd)
                to_close.append(fd)
            elif spec is None:
                child.append(i)
            else:
                child.append(spec if isinstance(spec, int) else spec.fileno())
        code, module = kwargs.pop("_code", None), kwargs.pop("_module", None)
        request = {"argv": cli_args, "code": code, "module": module,
                   "cwd": os.fspath(kwargs.get("cwd") or os.getcwd()),
                   "env": dict(kwargs["env"] if kwargs.get("env") is not None else os.environ),
                   "sigint_default": kwargs.get("preexec_fn") is not None}
        try:
            self.pid = zygote.spawn(request, child)
        finally:
            for fd in to_close:
                os.close(fd)

    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self._zygote.wait(self.pid, 0)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self.returncode = self._zygote.wait(self.pid, timeout)
            if self.returncode is None:
                if not self._zygote.ok:
                    raise OSError("the warm interpreter ended")
                raise subprocess.TimeoutExpired(self.args, timeout)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def communicate(self, input: Any = None, timeout: float | None = None) -> tuple[Any, Any]:
        out: dict[str, Any] = {}

        def drain(name: str) -> None:
            stream = getattr(self, name)
            out[name] = stream.read()
            stream.close()

        streams = [n for n in ("stdout", "stderr")
                   if getattr(self, n) is not None and not getattr(self, n).closed]
        readers = [threading.Thread(target=drain, args=(n,), daemon=True) for n in streams]
        for t in readers:
            t.start()
        if self.stdin is not None and not self.stdin.closed:
            try:
                if input is not None:
                    self.stdin.write(input)
                self.stdin.close()
            except BrokenPipeError:
                pass
        self.wait(timeout)
        for t in readers:
            t.join(timeout)
            if t.is_alive():
                raise subprocess.TimeoutExpired(self.args, timeout)
        return out.get("stdout"), out.get("stderr")

    def __enter__(self) -> _WarmPopen:
        return self

    def __exit__(self, *exc: Any) -> None:
        for s in (self.stdout, self.stderr, self.stdin):
            if s is not None:
                s.close()
        self.wait()


def Popen(args: Any, **kwargs: Any) -> Any:
    """``subprocess.Popen(args, **kwargs)``, from the warm interpreter for a ``cartpole_mj.cli``
    command (module docstring)."""
    cli_args = _warm_args(args, kwargs)
    zygote = _get_zygote() if cli_args is not None else None
    if zygote is None:
        return subprocess.Popen(args, **kwargs)
    return _WarmPopen(zygote, list(args), cli_args, **kwargs)


def python(code: str, *argv: Any, **kwargs: Any) -> Any:
    """``subprocess.Popen([sys.executable, "-c", code, *argv], **kwargs)``, from the warm interpreter.

    For a test whose point is what a Python program does in a process of its own (its exit, its
    children), not what it imports or how long it starts: the package's modules are imported already
    (module docstring); anything :func:`Popen` does not take falls back to :mod:`subprocess`.
    """
    args = [sys.executable, "-c", code, *map(os.fspath, argv)]
    rest = _warm_args(args, kwargs, code=True)
    zygote = _get_zygote() if rest is not None else None
    if zygote is None or rest is None:
        return subprocess.Popen(args, **kwargs)
    return _WarmPopen(zygote, args, rest[1:], _code=rest[0], **kwargs)


def python_module(module: str, *argv: Any, **kwargs: Any) -> Any:
    """``subprocess.Popen([sys.executable, "-m", module, *argv], **kwargs)``, from the warm interpreter
    (as :func:`python`: for a program whose imports and start-up are not what the test is about)."""
    args = [sys.executable, "-m", module, *map(os.fspath, argv)]
    rest = _warm_args([sys.executable, "-c", *args[2:]], kwargs, code=True)
    zygote = _get_zygote() if rest is not None else None
    if zygote is None or rest is None:
        return subprocess.Popen(args, **kwargs)
    return _WarmPopen(zygote, args, rest[1:], _module=module, **kwargs)


def run_python(code: str, *argv: Any, **kwargs: Any) -> subprocess.CompletedProcess:
    """``subprocess.run([sys.executable, "-c", code, *argv], **kwargs)`` with :func:`python`."""
    return run([sys.executable, "-c", code, *argv], _popen=lambda a, **k: python(code, *argv, **k), **kwargs)


def run(args: Any, *, input: Any = None, capture_output: bool = False, timeout: float | None = None,
        check: bool = False, _popen: Any = None, **kwargs: Any) -> subprocess.CompletedProcess:
    """``subprocess.run`` with :func:`Popen`."""
    if capture_output:
        kwargs["stdout"] = kwargs["stderr"] = subprocess.PIPE
    if input is not None:
        kwargs["stdin"] = subprocess.PIPE
    with (_popen or Popen)(args, **kwargs) as proc:
        try:
            out, err = proc.communicate(input, timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise
    result = subprocess.CompletedProcess(args, proc.returncode, out, err)
    if check:
        result.check_returncode()
    return result
