"""Output paths on the command line: one rule for every command.

* An empty path (``--out ''``) is refused: it would silently mean the current directory
  (write ``.`` for that).
* Missing parent directories of an output directory or file are created (like ``mkdir -p``), after
  every check has passed and right before the first write; an existing file where a directory must
  be, or a location that cannot be created or written, is refused before any work.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["ensure_parent", "output_path"]


def output_path(text: str) -> Path:
    """An argparse type: a non-empty path (``''`` would silently be the current directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty path (give a name; '.' is the current directory)")
    return Path(text)


def ensure_parent(path: Path | None) -> Path | None:
    """Create the missing parent directories of the output file ``path`` (checked before)."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    return path
