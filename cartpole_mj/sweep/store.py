"""Durable sweep results: one Parquet part per finished chunk, consolidated into ``results.parquet``.

Layout of the output directory::

    DIR/sweep.json          spec fingerprint (refuses to mix two different sweeps in one directory)
    DIR/scenarios.parquet   the expanded scenario list, every seed included (also scenarios.csv)
    DIR/parts/chunk-000012.parquet   rows of chunk 12, written atomically as soon as it finishes
    DIR/results.parquet     all finished rows sorted by run_id (rewritten as chunks finish)

A part is written to a temporary name and renamed, so a killed sweep leaves only complete parts;
``--resume`` skips every chunk that has a part and recomputes nothing else.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from .spec import Scenario, SweepSpec

__all__ = ["ResultStore", "StoreError", "spec_fingerprint"]


class StoreError(ValueError):
    """The output directory cannot be used (names the option)."""


def spec_fingerprint(spec: SweepSpec) -> str:
    """SHA-256 of the spec's content (parsed TOML, canonical JSON)."""
    return hashlib.sha256(json.dumps(spec.raw, sort_keys=True, default=str).encode()).hexdigest()


def _atomic_write_table(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class ResultStore:
    """The output directory of one sweep (see module docstring).

    Parameters
    ----------
    out : Path
        Output directory (created).
    spec : SweepSpec
        The sweep; its fingerprint is stored and checked on resume.
    scenarios : list of Scenario
        Its expansion (written next to the results).
    resume : bool
        Continue a sweep already in ``out``; without it a non-empty sweep directory is an error.
    consolidate_every : float
        Minimum seconds between rewrites of ``results.parquet`` while the sweep runs.
    """

    def __init__(self, out: Path, spec: SweepSpec, scenarios: list[Scenario], resume: bool = False,
                 consolidate_every: float = 2.0) -> None:
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.fingerprint = spec_fingerprint(spec)
        self.consolidate_every = consolidate_every
        self._last = 0.0
        meta_path = self.out / "sweep.json"
        if self.out.exists() and not self.out.is_dir():
            raise StoreError(f"--out: {self.out} exists and is not a directory")
        if meta_path.exists():
            meta = json.loads(meta_path.read_text())
            if not resume:
                raise StoreError(f"--out: {self.out} already holds sweep {meta.get('name')!r}; "
                                 "pass --resume to continue it or choose another directory")
            if meta.get("fingerprint") != self.fingerprint:
                raise StoreError(f"--resume: {self.out} holds a different sweep "
                                 f"({meta.get('name')!r}, other spec content)")
        self.parts.mkdir(parents=True, exist_ok=True)
        if not meta_path.exists():
            meta = {"name": spec.name, "source": spec.source, "fingerprint": self.fingerprint,
                    "seed": spec.seed, "n_runs": len(scenarios),
                    "n_chunks": len({s.chunk for s in scenarios}), "engine": spec.engine}
            tmp = meta_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(meta, indent=2) + "\n")
            os.replace(tmp, meta_path)
        table = pa.Table.from_pylist([s.row() for s in scenarios])
        _atomic_write_table(table, self.out / "scenarios.parquet")
        pacsv.write_csv(table, self.out / "scenarios.csv")

    def part_path(self, chunk: int) -> Path:
        """Where chunk ``chunk`` is stored."""
        return self.parts / f"chunk-{chunk:06d}.parquet"

    def done_chunks(self) -> set[int]:
        """Chunks with a complete part on disk."""
        return {int(p.stem.split("-")[1]) for p in self.parts.glob("chunk-*.parquet")}

    def write_chunk(self, chunk: int, rows: list[dict[str, Any]]) -> None:
        """Persist the rows of a finished chunk (atomically), then maybe refresh ``results.parquet``."""
        _atomic_write_table(pa.Table.from_pylist(rows), self.part_path(chunk))
        if time.monotonic() - self._last >= self.consolidate_every:
            self.consolidate()

    def table(self) -> pa.Table:
        """Every finished row, sorted by ``run_id``."""
        paths = sorted(self.parts.glob("chunk-*.parquet"))
        if not paths:
            return pa.table({})
        table = pa.concat_tables([pq.read_table(p) for p in paths], promote_options="default")
        return table.sort_by("run_id")

    def consolidate(self) -> Path:
        """Rewrite ``results.parquet`` from the parts (atomically)."""
        self._last = time.monotonic()
        path = self.out / "results.parquet"
        table = self.table()
        if table.num_columns:
            _atomic_write_table(table, path)
        return path
