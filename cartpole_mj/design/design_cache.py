"""On-disk cache of expensive designs (the optimal swing-up's iLQR plan: seconds to a minute of CPU each).

A design is a deterministic function of its arguments, the package's code and the numerical
libraries. :func:`disk_cached` stores its result under a key that is the SHA-256 of the arguments'
``repr`` (floats exactly), the source of every module and model file of :mod:`cartpole_mj`, the
versions of ``mujoco``, ``dm_control``, ``numpy``, ``scipy``, ``control`` and Python, and the machine's
architecture and OS. Any change of code or library is a new key, and a hit returns exactly the stored
result (a test checks that it equals the computation bit for bit); what the key cannot see (the BLAS
build, the CPU's vector units) may change the last bits of a recomputation, so do not share one cache
directory between different machines. Warnings the design raised are stored (once each) and raised
again on a hit.

Concurrent processes (pytest-xdist workers, a sweep's workers) compute each design once: a process
that finds no entry takes an exclusive lock on ``.locks/<entry>.lock`` in the cache directory
(``flock``; the file is removed when the design is done, and the lock is released, also when the
process dies), looks again and computes only if the entry is still missing; the others wait for it,
then read its entry. Where no lock can be taken (no ``fcntl``, an unwritable directory) the design
is computed without waiting.

Where: ``$CARTPOLE_MJ_CACHE`` (a directory; ``off``, ``0`` or empty disables the cache), default
``$XDG_CACHE_HOME/cartpole-mj`` (``~/.cache/cartpole-mj``). Files are ``.npz`` (no pickle) plus a JSON
header, written atomically (a temporary file renamed into place), so concurrent workers do not see a
half-written entry. Remove the directory to clear the cache.

An entry proves what it is: its header stores the full key material (the design's name, the ``repr``
of its arguments, which name the law, the stabiliser, the plant parameters and any design source, and
the code fingerprint) and a SHA-256 digest of the stored result (every array's name, dtype, shape and
bytes, the result header and the stored warnings). A lookup uses an entry only if its key material
equals the lookup's exactly and its digest matches its content; anything else (an entry copied or
renamed over another, an edited, truncated or foreign file, a file from before this check) is
recomputed and replaced, with one ``RuntimeWarning`` naming the file. Only regular files are read:
the entry's path is checked with ``os.lstat`` before it is opened, and opened with
``O_NONBLOCK | O_NOFOLLOW`` (checked again with ``fstat``), so a FIFO, a directory, a socket or a
symlink (to a device or anywhere) at an entry's path is never opened or followed; it is ignored
with the same warning, and replaced by the new entry where the rename can (a directory stays, the
design is then not stored).
"""

from __future__ import annotations

import builtins
import contextlib
import functools
import hashlib
import json
import os
import stat
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["cache_dir", "disk_cached"]

_OFF = {"", "0", "off", "none", "false", "no"}


def cache_dir() -> Path | None:
    """The cache directory, or ``None`` when the cache is disabled (``CARTPOLE_MJ_CACHE``)."""
    env = os.environ.get("CARTPOLE_MJ_CACHE")
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cartpole-mj"


@functools.cache
def _code_fingerprint() -> str:
    """SHA-256 over the package's source and model files and the simulators' versions."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    def ver(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:  # pragma: no cover - all are dependencies
            return "?"

    libs = " ".join(f"{n} {ver(n)}" for n in ("mujoco", "dm_control", "numpy", "scipy", "control"))
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(f"{libs} python {sys.version} {platform.machine()} {platform.system()}".encode())
    for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".xml") and p.is_file()):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _key_material(name: str, args: tuple, kwargs: dict) -> str:
    """The full text the key hashes: the design's name, its arguments and the code fingerprint."""
    return repr((name, args, sorted(kwargs.items()), _code_fingerprint()))


def _key(name: str, args: tuple, kwargs: dict) -> str:
    return hashlib.sha256(_key_material(name, args, kwargs).encode()).hexdigest()[:32]


def _digest(arrays: dict[str, np.ndarray], result_header: Any, raised: Any) -> str:
    """SHA-256 of a stored result: each array's name, dtype, shape and bytes, then the result header
    and the warnings to raise again."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    h.update(json.dumps([result_header, raised], sort_keys=True).encode())
    return h.hexdigest()


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISLNK, "a symlink"),
          (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"))


def _kind(mode: int) -> str:
    """What a non-regular file is, in words."""
    return next((word for test, word in _KINDS if test(mode)), "not a regular file")


class _BadEntryError(Exception):
    """An entry that is not the lookup's design (message: why); ``replaceable``: the rename can replace
    it (every kind but a directory)."""

    def __init__(self, message: str, replaceable: bool = True) -> None:
        super().__init__(message)
        self.replaceable = replaceable


def _read_entry(path: Path, material: str) -> tuple[dict[str, np.ndarray], dict] | None:
    """The arrays and header of the entry at ``path`` if it is the design of key ``material``;
    ``None`` if there is no entry. Raises :class:`_BadEntryError` for anything else (module docstring)."""
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):  # no entry (the write then says why it fails)
        return None
    except OSError as exc:  # e.g. a directory without search permission
        raise _BadEntryError(f"cannot be inspected ({exc})", replaceable=False) from None
    if not stat.S_ISREG(st.st_mode):
        raise _BadEntryError(f"is {_kind(st.st_mode)}, not a regular file; ignored without opening it",
                        replaceable=not stat.S_ISDIR(st.st_mode))
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise _BadEntryError(f"unreadable ({exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # swapped between lstat and open
            raise _BadEntryError(f"is {_kind(st.st_mode)}, not a regular file; ignored")
        with os.fdopen(fd, "rb", closefd=False) as raw:
            try:  # the header first: a foreign entry's arrays are never loaded
                with np.load(raw, allow_pickle=False) as f:
                    header = json.loads(str(f["__header__"]))
                    stored_material, digest = header["key_material"], header["digest"]
                    result_header = header["result"]
                    if stored_material != material:
                        raise _BadEntryError(f"holds another design ({_summary(stored_material)}), not the "
                                             f"one looked up ({_summary(material)})")
                    arrays = {k: f[k] for k in f.files if k != "__header__"}
            except _BadEntryError:
                raise
            except Exception as exc:  # corrupt, truncated, foreign or older file
                raise _BadEntryError(f"unreadable ({type(exc).__name__}: {exc})") from None
    except OSError as exc:
        raise _BadEntryError(f"unreadable ({exc})") from None
    finally:
        os.close(fd)
    if digest != _digest(arrays, result_header, header.get("warnings", [])):
        raise _BadEntryError("content does not match its digest (edited or damaged)")
    return arrays, header


def _summary(material: Any, width: int = 160) -> str:
    """The start of a key material, for a warning."""
    text = str(material)
    return text if len(text) <= width else text[:width] + "..."


def disk_cached(name: str, to_arrays: Callable[[Any], tuple[dict[str, np.ndarray], dict]],
                from_arrays: Callable[[dict[str, np.ndarray], dict], Any]) -> Callable:
    """Decorator: cache the function's result on disk (module docstring).

    Parameters
    ----------
    name : str
        The design's name (part of the key and of the file name).
    to_arrays : callable
        ``result -> (arrays, header)``: numpy arrays and a JSON-serialisable dict.
    from_arrays : callable
        ``(arrays, header) -> result``, the inverse.
    """

    def decorate(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            root = cache_dir()
            if root is None:
                return fn(*args, **kwargs)
            material = _key_material(name, args, kwargs)
            path = root / f"{name}-{hashlib.sha256(material.encode()).hexdigest()[:32]}.npz"
            found, store, absent = _lookup(path, material, from_arrays)
            lock = _lock(root, path.stem) if absent else None
            try:
                if absent:  # another process may have computed it while this one waited (or locked)
                    found, store, absent = _lookup(path, material, from_arrays)
                if found is not _MISS:
                    return found
                if absent:
                    print(f"cartpole-mj: computing the {name} design (cached in {root})",
                          file=sys.stderr, flush=True)
                return _compute(fn, args, kwargs, root, path, name, material, to_arrays, store)
            finally:
                if lock is not None:
                    _unlock(root, path.stem, lock)

        return wrapper

    return decorate


_MISS = object()
"""The result of :func:`_lookup` when there is no usable entry."""


def _lookup(path: Path, material: str, from_arrays: Callable) -> tuple[Any, bool, bool]:
    """``(result, store, absent)``: the stored design at ``path`` (its warnings raised again) or
    ``_MISS``; whether a computed result can be stored there (a bad entry warns once; module
    docstring); whether there is no entry at all."""
    try:
        entry = _read_entry(path, material)
        if entry is None:
            return _MISS, True, True
        arrays, header = entry
        result = from_arrays(arrays, header["result"])
        replay = [(_category(str(c)), str(m)) for c, m in header.get("warnings", [])]
    except Exception as exc:  # not this design: recompute and replace it (one warning)
        why = (str(exc) if isinstance(exc, _BadEntryError)
               else f"unreadable ({type(exc).__name__}: {exc})")
        store = getattr(exc, "replaceable", True)
        tail = "" if store else " (the result is not stored: the path cannot be replaced)"
        warnings.warn(f"design cache entry {path} {why}; recomputing{tail}", RuntimeWarning,
                      stacklevel=3)
        return _MISS, store, False
    for cat, message in replay:
        warnings.warn(message, cat, stacklevel=3)
    return result, True, False


def _lock(root: Path, stem: str) -> int | None:
    """An exclusive lock (``flock``) on ``<root>/.locks/<stem>.lock``, held until the returned
    descriptor is closed, so that concurrent processes (pytest-xdist workers, a sweep's workers)
    compute each design once: the others wait, then read the entry. ``None`` (no lock: the design is
    computed without waiting) where locks are unavailable: no ``fcntl``, an unwritable directory, or
    anything but a regular file at the lock's path (never followed: ``O_NOFOLLOW``)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return None
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0)
    locks = root / ".locks"
    for attempt in range(3):  # a finishing holder may remove .locks between the mkdir and the open
        try:
            locks.mkdir(parents=True, exist_ok=True)
            fd = os.open(locks / f"{stem}.lock", flags, 0o600)
            break
        except FileNotFoundError:
            if attempt == 2:
                return None
        except OSError:
            return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError("not a regular file")
        fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:
        os.close(fd)
        return None
    return fd


def _unlock(root: Path, stem: str, fd: int) -> None:
    """Remove the lock file (and ``.locks`` once empty), then release the lock. Safe for the waiters:
    the entry is written before, so a process that looked before the write and locks the new file
    finds it; one waiting on the removed file looks again once it holds it."""
    locks = root / ".locks"
    try:
        with contextlib.suppress(OSError):
            os.unlink(locks / f"{stem}.lock")
        with contextlib.suppress(OSError):
            os.rmdir(locks)  # fails while another lock file is there
    finally:
        os.close(fd)


def _compute(fn: Callable, args: tuple, kwargs: dict, root: Path, path: Path, name: str, material: str,
             to_arrays: Callable, store: bool) -> Any:
    """Compute the design, pass its warnings on (each once, also when it raised) and store it."""
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = fn(*args, **kwargs)
    finally:  # pass the design's warnings on (also when it raised), each once
        seen = []
        for w in caught:
            if (w.category, str(w.message)) not in seen:
                seen.append((w.category, str(w.message)))
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    arrays, header = to_arrays(result)
    raised = [[c.__name__, m] for c, m in seen]
    if store:
        _write(root, path, name, arrays, {"result": header, "warnings": raised,
                                          "key_material": material,
                                          "digest": _digest(arrays, header, raised)})
    return result


def _category(name: str) -> type[Warning]:
    """The built-in warning class ``name`` (``RuntimeWarning`` for anything else)."""
    cat = getattr(builtins, name, RuntimeWarning)
    return cat if isinstance(cat, type) and issubclass(cat, Warning) else RuntimeWarning


def _write(root: Path, path: Path, name: str, arrays: dict[str, np.ndarray], header: dict) -> None:
    """Write an entry atomically (temporary file, then rename); a failure only warns."""
    tmp = None
    try:
        root.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=root, prefix=f".{name}-", suffix=".npz")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, __header__=np.array(json.dumps(header)), **arrays)
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:  # a read-only or full disk must not fail the design
        warnings.warn(f"design cache not written to {root}: {exc}", RuntimeWarning, stacklevel=4)
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
