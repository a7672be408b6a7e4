"""Writing files whole or not at all: the one atomic write of the package.

Every output (plant files, trajectories, metrics, sweep parts, figures) is written to a hidden
temporary name in its own directory and renamed over the target when complete
(:func:`atomic_write`), so a full disk, an unwritable path or a stop signal leaves the target as it
was. Any ``OSError`` becomes one :class:`OutputError` naming the file (the command line prints it as
one line and exits 1). It sits in the bottom layer so that every layer writes the same way;
:mod:`cartpole_mj.simulation.outdir` adds the claim of an output directory.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["OutputError", "atomic_path", "atomic_write", "write_text", "write_with"]


class OutputError(OSError):
    """An output file could not be written (full disk, read-only, permissions); names the path."""


def atomic_path(path: Path, keep_suffix: bool = False) -> Path:
    """The temporary name :func:`atomic_write` uses for ``path`` (same directory, hidden, per pid)."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp" + (path.suffix if keep_suffix else ""))


@contextlib.contextmanager
def atomic_write(path: str | Path, option: str = "--out", keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is renamed to ``path`` (module docstring).

    Any ``OSError`` while writing or renaming becomes :class:`OutputError` naming ``path``; the
    temporary file is removed and ``path`` is left as it was. ``keep_suffix``: the temporary name
    ends in ``path``'s suffix too (for writers that choose the format by it).
    """
    path = Path(path)
    tmp = atomic_path(path, keep_suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except OutputError:  # from a nested write: it names its own file
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise OutputError(exc.errno, f"{option}: cannot write {path}: "
                          f"{exc.strerror or ' '.join(str(exc).split())}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text(path: str | Path, text: str, option: str = "--out") -> Path:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    path = Path(path)
    with atomic_write(path, option) as tmp:
        tmp.write_text(text)
    return path


def write_with(path: str | Path, write: Callable[[Path], Any], option: str = "--out") -> Path:
    """Call ``write(tmp)`` and rename ``tmp`` to ``path`` (:func:`atomic_write`)."""
    path = Path(path)
    with atomic_write(path, option) as tmp:
        write(tmp)
    return path
