"""Output directories: exclusive ownership (a claim) and files written whole or not at all.

**Claim.** :func:`claim` makes this process the only writer of a directory (``sweep --out``,
``run --out``, ``experiment --out``) until :meth:`Claim.release`. The claim is the file
``DIR/.cartpole-mj.lock``, created with ``O_CREAT | O_EXCL`` (only one process can create it), held
with ``flock`` and holding ``{"pid", "host", "since", "command"}``. A second process finds it and
is refused (:class:`ClaimError`, one line naming the directory and the owner) before it writes
anything. A claim left by a process that died (``kill -9``, a crash: the kernel released its
``flock``, and its pid is gone on this host) is stale and taken over in place, so ``--resume`` after a
kill works; a claim of another host is never taken over (remove the file if that process is gone).

**Atomic files.** :func:`atomic_write` writes ``path`` through a temporary file in the same directory
and renames it over ``path``; on any error (a full disk: ``ENOSPC``, a read-only file system) the
temporary file is removed, ``path`` keeps its old content and :class:`OutputError` names the path.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from cartpole_mj.schema.files import OutputError, atomic_path, atomic_write, write_text, write_with

__all__ = ["LOCK_NAME", "Claim", "ClaimError", "OutputError", "atomic_path", "atomic_write", "claim",
           "pid_alive", "replace_dir", "write_text", "write_with"]

LOCK_NAME = ".cartpole-mj.lock"
"""Name of the claim file inside a claimed directory."""
_SETTLE_S = 2.0
"""How long an empty claim file counts as being written by its creator (then: left by a dead one)."""

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]


class ClaimError(ValueError):
    """The directory is owned by another live process (the message names it and the owner)."""


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host (one we may not signal counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError):
        return False
    return True


def _flock(fd: int) -> bool | None:
    """Take the exclusive flock of ``fd`` without waiting: True, False (held elsewhere), None (no flock)."""
    if fcntl is None:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as exc:
        if exc.errno in (errno.EAGAIN, errno.EACCES):
            return False
        return None  # the file system has no flock (ENOLCK, EOPNOTSUPP): the pid alone decides
    return True


def _read_owner(fd: int) -> dict[str, Any] | None:
    os.lseek(fd, 0, os.SEEK_SET)
    raw = b""
    while chunk := os.read(fd, 65536):
        raw += chunk
        if len(raw) > 65536:
            break
    try:
        owner = json.loads(raw.decode())
    except (UnicodeDecodeError, ValueError):
        return None
    return owner if isinstance(owner, dict) else None


def _describe(owner: dict[str, Any] | None) -> str:
    if not owner:
        return "another process"
    return f"pid {owner.get('pid')} on {owner.get('host')} since {owner.get('since')}"


def _same_file(fd: int, path: Path) -> bool:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


class Claim:
    """This process's ownership of ``directory`` (from :func:`claim`); release it when done."""

    def __init__(self, directory: Path, fd: int, created: list[Path]) -> None:
        self.directory = directory
        self.path = directory / LOCK_NAME
        self._fd: int | None = fd
        self._created = created

    def release(self, keep: bool = True) -> None:
        """Give the directory up (removes the claim file).

        ``keep=False`` also removes the directories :func:`claim` created, if they are empty
        (a command that failed before it wrote anything leaves nothing behind).
        """
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            if _same_file(self._fd, self.path):
                self.path.unlink()
        os.close(self._fd)
        self._fd = None
        if not keep:
            for d in self._created:  # innermost first
                with contextlib.suppress(OSError):
                    d.rmdir()  # only if empty
        self._created = []

    def __del__(self) -> None:  # a store dropped without close() (a library user) frees the directory
        with contextlib.suppress(Exception):
            self.release()

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        self.release(keep=exc_type is None)


def claim(directory: str | Path, option: str = "--out", command: str = "") -> Claim:
    """Own ``directory`` exclusively (created with its parents if missing); see the module docstring.

    Raises
    ------
    ClaimError
        Another live process owns it (``"{option}: {directory} is in use by pid ... on ..."``).
    OutputError
        The directory or its claim file cannot be created.
    """
    directory = Path(directory)
    lock = directory / LOCK_NAME
    created = [d for d in (directory, *directory.parents) if not d.exists()]
    host = socket.gethostname()
    first_empty: float | None = None
    for _ in range(1000):
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(exc.errno, f"{option}: cannot create directory {directory}: "
                              f"{exc.strerror}") from None
        fresh = True
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
        except FileExistsError:
            fresh = False
            try:
                fd = os.open(lock, os.O_RDWR)
            except FileNotFoundError:  # released meanwhile: try to create it again
                continue
            except OSError as exc:
                raise OutputError(exc.errno, f"{option}: cannot open {lock}: {exc.strerror}") from None
        except FileNotFoundError:  # the directory vanished meanwhile
            continue
        except OSError as exc:
            raise OutputError(exc.errno, f"{option}: cannot write in {directory}: {exc.strerror}") from None
        try:
            locked = _flock(fd)
            if fresh:  # ours: a process looking at it backs off while it is empty; wait for it
                deadline = time.monotonic() + 5 * _SETTLE_S
                while locked is False and time.monotonic() < deadline:
                    time.sleep(0.005)
                    locked = _flock(fd)
                if locked is False or _read_owner(fd) is not None or not _same_file(fd, lock):
                    os.close(fd)  # taken over meanwhile (we were stopped for seconds): not ours
                    fresh = False
                    continue
            elif locked is False:  # a live process holds it
                owner = _read_owner(fd)
                if owner is None:  # its creator is just writing it
                    os.close(fd)
                    time.sleep(0.01)
                    continue
                raise ClaimError(f"{option}: {directory} is in use by {_describe(owner)} "
                                 f"(claim {lock}); wait for it or choose another directory")
            elif not _same_file(fd, lock):  # released and removed between our open and our lock
                os.close(fd)
                continue
            else:
                owner = _read_owner(fd)
                if owner is None:  # being written by its creator, or left empty by a dead one
                    now = time.monotonic()
                    first_empty = now if first_empty is None else first_empty
                    if now - first_empty < _SETTLE_S:
                        os.close(fd)
                        time.sleep(0.02)
                        continue
                elif owner.get("host") != host:
                    raise ClaimError(f"{option}: {directory} is in use by {_describe(owner)} "
                                     f"(claim {lock}); remove that file if the process is gone")
                elif (isinstance(owner.get("pid"), int) and owner["pid"] != os.getpid()
                      and pid_alive(owner["pid"])):
                    raise ClaimError(f"{option}: {directory} is in use by {_describe(owner)} "
                                     f"(claim {lock}); wait for it or choose another directory")
                # else: stale (its process is gone on this host) -> take it over in place
            record = {"pid": os.getpid(), "host": host,
                      "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                      "command": command or " ".join(sys.argv[:3])}
            data = (json.dumps(record) + "\n").encode()
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, data, 0)
            except OSError as exc:
                raise OutputError(exc.errno, f"{option}: cannot write {lock}: {exc.strerror}") from None
            return Claim(directory, fd, created)
        except BaseException:
            with contextlib.suppress(OSError):
                if fresh:
                    os.unlink(lock)
                os.close(fd)
            if fresh:
                for d in created:
                    with contextlib.suppress(OSError):
                        d.rmdir()
            raise
    raise ClaimError(f"{option}: could not claim {directory} (its claim file {lock} keeps changing)")


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False where unsupported."""
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def replace_dir(staged: Path, target: Path) -> None:
    """Put the finished directory ``staged`` at ``target`` (same file system), replacing what was there.

    An existing ``target`` is swapped atomically with ``staged`` where the kernel can (Linux), so
    ``target`` is always either the old or the new directory, never a mix; the old one is removed.
    """
    import shutil

    if not target.exists():
        os.rename(staged, target)
        return
    if _exchange(staged, target):
        shutil.rmtree(staged, ignore_errors=True)  # now the old directory
        return
    old = target.with_name(f".{target.name}.{os.getpid()}.old")
    os.rename(target, old)
    os.rename(staged, target)
    shutil.rmtree(old, ignore_errors=True)
