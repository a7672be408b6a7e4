"""Durable sweep results: one Parquet part per finished chunk, consolidated into ``results.parquet``.

Layout of the output directory::

    DIR/sweep.json          spec fingerprint (refuses to mix two different sweeps in one directory)
    DIR/scenarios.parquet   the expanded scenario list, every seed included (also scenarios.csv)
    DIR/parts/chunk-000012.parquet   rows of chunk 12, written atomically as soon as it finishes
    DIR/results.parquet     all finished rows sorted by run_id (rewritten as chunks finish)

A part is written to a temporary name and renamed, so a killed sweep leaves only complete parts.
Its bytes are made where the chunk ran (:func:`encode_part`, in the worker), so the driver only
writes them (:meth:`ResultStore.write_part`): the same file as :meth:`ResultStore.write_chunk` of
the rows, without the driver's CPU competing with the workers for the cores.
Each part carries, in its Parquet schema metadata, the spec fingerprint, its chunk index, its run
ids and a SHA-256 of its rows (:func:`rows_digest`). ``--resume`` trusts a part only if it can be
read and all four match (:meth:`ResultStore.verify_part`); a part that fails (truncated, empty,
copied over another chunk, edited, from another sweep) is moved to ``DIR/rejected/``, reported in
one line on stderr and its chunk recomputed, so no run is lost or counted twice. Other files in
``parts/`` are reported once and ignored.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from cartpole_mj.simulation.outdir import ClaimError, OutputError, atomic_write, claim
from cartpole_mj.sweep.spec import Scenario, SweepSpec

__all__ = ["EncodedPart", "ResultStore", "StoreError", "check_part", "encode_part", "rows_digest",
           "spec_fingerprint"]

META_KEY = b"cartpole_mj.part"
"""Schema-metadata key of a part's record: ``{"fingerprint", "chunk", "run_ids", "sha256"}``."""
RESULTS_KEY = b"cartpole_mj.results"
"""Schema-metadata key of ``results.parquet``'s record: ``{"fingerprint", "n_rows", "chunks"}`` (the
:func:`rows_digest` of each chunk's rows, by chunk index: :func:`cartpole_mj.results.load` checks them)."""
_PART_NAME = re.compile(r"chunk-(\d{6})\.parquet")


class StoreError(ValueError):
    """The output directory cannot be used (names the option)."""


def spec_fingerprint(spec: SweepSpec) -> str:
    """SHA-256 of the spec's content (parsed TOML, canonical JSON).

    With a plant file (``[base] plant_file`` or ``sweep --plant-file``) the values read from it are part
    of the content too: resuming with another plant file, or one edited since, is refused. Specs
    without a plant file keep the fingerprint of the TOML alone.
    """
    content: Any = spec.raw
    if spec.plant_file_keys:
        content = {"spec": spec.raw, "plant_file": {k: spec.base[k] for k in spec.plant_file_keys}}
    return hashlib.sha256(json.dumps(content, sort_keys=True, default=str).encode()).hexdigest()


def _canonical(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # nan / inf / -inf: JSON has no literal for them
    return value


def rows_digest(rows: list[dict[str, Any]]) -> str:
    """SHA-256 of rows (canonical JSON: sorted keys, exact float repr), as read back from Parquet."""
    canon = [{k: _canonical(v) for k, v in row.items()} for row in rows]
    return hashlib.sha256(json.dumps(canon, sort_keys=True, default=str).encode()).hexdigest()


def _atomic_write_table(table: pa.Table, path: Path) -> None:
    """Write ``path`` whole or not at all (:func:`cartpole_mj.simulation.outdir.atomic_write`)."""
    with atomic_write(path) as tmp:
        pq.write_table(table, tmp)


@dataclass(frozen=True)
class EncodedPart:
    """The Parquet file of one chunk's part, ready to be written (:func:`encode_part`)."""

    chunk: int
    run_ids: list[int]
    data: bytes
    """The file's bytes: rows, schema and the part record (:data:`META_KEY`)."""


def encode_part(rows: list[dict[str, Any]], fingerprint: str, chunk: int) -> EncodedPart:
    """The part file of ``rows`` (chunk ``chunk`` of the sweep ``fingerprint``) as bytes.

    Byte for byte what :meth:`ResultStore.write_chunk` writes for the same rows; a worker calls it so
    that the driver only writes the bytes (module docstring).
    """
    table = pa.Table.from_pylist(rows)
    ids = [r["run_id"] for r in rows]
    rec = {"fingerprint": fingerprint, "chunk": chunk, "run_ids": ids,
           "sha256": rows_digest(table.to_pylist())}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           META_KEY: json.dumps(rec).encode()})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return EncodedPart(chunk, ids, sink.getvalue().to_pybytes())


def check_part(path: Path, fingerprint: str, chunk: int, expected: list[int] | None) -> str | None:
    """Why the part ``path`` cannot be trusted as chunk ``chunk`` of the sweep ``fingerprint`` (None: it can).

    The one check of a part, used by ``--resume`` (:meth:`ResultStore.verify_part`) and by
    :func:`cartpole_mj.results.load`: readable, its record present, written by this sweep spec, for
    this chunk, with the chunk's run ids (``expected``) and an unchanged checksum of its rows.
    """
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        return f"unreadable ({' '.join(str(exc).split())})"
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        return "no part record in its metadata (not written by this version)"
    try:
        rec = json.loads(raw)
        rec_fp, rec_chunk, rec_ids, digest = rec["fingerprint"], rec["chunk"], rec["run_ids"], rec["sha256"]
    except (ValueError, TypeError, KeyError):
        return "its part record is corrupt"
    if rec_fp != fingerprint:
        return "written by another sweep spec"
    if rec_chunk != chunk:
        return f"holds chunk {rec_chunk}, not chunk {chunk}"
    if expected is None:
        return f"this sweep has no chunk {chunk}"
    rows = table.to_pylist()
    ids = [r.get("run_id") for r in rows]
    if rec_ids != expected or ids != expected:
        return f"run ids {_span(ids)} instead of {_span(expected)}"
    if rows_digest(rows) != digest:
        return "checksum mismatch (rows changed since written)"
    return None


CONSOLIDATE_SHARE = 20.0
"""The interval between rewrites of ``results.parquet`` is at least this many times the last
rewrite's duration (the driver spends at most ~1/20 of its time rewriting it)."""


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
        Minimum seconds between rewrites of ``results.parquet`` while the sweep runs; the interval
        also grows to :data:`CONSOLIDATE_SHARE` times the last rewrite's duration, so that rewriting
        a large sweep's results never takes more than ~5 % of the driver's time.
    """

    def __init__(self, out: Path, spec: SweepSpec, scenarios: list[Scenario], resume: bool = False,
                 consolidate_every: float = 2.0) -> None:
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.fingerprint = spec_fingerprint(spec)
        self.consolidate_every = consolidate_every
        self._last = 0.0
        self._interval = consolidate_every
        self._tables: dict[int, pa.Table] = {}  # parts read back (immutable once written), by chunk
        self._done: set[int] | None = None  # verified or written chunks (None: not looked yet)
        meta_path = self.out / "sweep.json"
        if self.out.exists() and not self.out.is_dir():
            raise StoreError(f"--out: {self.out} exists and is not a directory")
        self.n_runs = len(scenarios)
        self.run_ids: dict[int, list[int]] = {}
        for sc in scenarios:
            self.run_ids.setdefault(sc.chunk, []).append(sc.run_id)
        try:  # this process is the directory's only writer until close() (before looking into it)
            self._claim = claim(self.out, "--out", f"sweep {spec.name}")
        except ClaimError as exc:
            raise StoreError(str(exc)) from None
        try:
            self._open(spec, scenarios, meta_path, resume)
        except BaseException:
            self._claim.release(keep=False)
            raise

    def close(self) -> None:
        """Give up the claim on the directory (the sweep is over, or failed)."""
        self._claim.release()

    def _open(self, spec: SweepSpec, scenarios: list[Scenario], meta_path: Path, resume: bool) -> None:
        if meta_path.exists():
            meta = _read_meta(meta_path)
            if not resume:
                raise StoreError(f"--out: {self.out} already holds sweep {meta.get('name')!r}; "
                                 "pass --resume to continue it or choose another directory")
            if meta.get("fingerprint") != self.fingerprint:
                raise StoreError(f"--resume: {self.out} holds a different sweep "
                                 f"({meta.get('name')!r}, other spec content)")
        fresh = not meta_path.exists()
        made = [p for p in (self.parts, self.out / "scenarios.parquet", self.out / "scenarios.csv",
                            meta_path) if not p.exists()]
        try:  # sweep.json last: it marks the directory as this sweep's
            try:
                self.parts.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(exc.errno, f"--out: cannot create {self.parts}: {exc.strerror}") from None
            table = pa.Table.from_pylist([s.row() for s in scenarios])
            _atomic_write_table(table, self.out / "scenarios.parquet")
            with atomic_write(self.out / "scenarios.csv") as tmp:
                pacsv.write_csv(table, tmp)
            if fresh:
                meta = {"name": spec.name, "source": spec.source, "fingerprint": self.fingerprint,
                        "seed": spec.seed, "n_runs": len(scenarios),
                        "n_chunks": len({s.chunk for s in scenarios}), "engine": spec.engine}
                with atomic_write(meta_path) as tmp:
                    tmp.write_text(json.dumps(meta, indent=2) + "\n")
        except BaseException:
            for p in reversed(made):  # a new directory that could not be set up is left as it was
                with contextlib.suppress(OSError):
                    p.rmdir() if p == self.parts else p.unlink()
            raise

    def part_path(self, chunk: int) -> Path:
        """Where chunk ``chunk`` is stored."""
        return self.parts / f"chunk-{chunk:06d}.parquet"

    def verify_part(self, chunk: int, path: Path) -> str | None:
        """Why the part ``path`` cannot be trusted as chunk ``chunk`` (None: it can); :func:`check_part`."""
        return check_part(path, self.fingerprint, chunk, self.run_ids.get(chunk))

    def done_chunks(self) -> set[int]:
        """Chunks whose part on disk passes :meth:`verify_part`.

        A part that fails is moved to ``DIR/rejected/`` (one line on stderr each) so its chunk is
        recomputed; any other file in ``parts/`` is reported and ignored; temporary files of a
        killed sweep are removed.
        """
        done: set[int] = set()
        self._tables.clear()
        for path in sorted(self.parts.iterdir()):
            if path.name.startswith(".") and path.name.endswith(".tmp"):
                path.unlink(missing_ok=True)  # an unfinished write of a killed sweep
                continue
            m = _PART_NAME.fullmatch(path.name)
            if m is None or not path.is_file() or int(m.group(1)) not in self.run_ids:
                print(f"sweep: ignoring {path} (not a part of this sweep)", file=sys.stderr)
                continue
            chunk = int(m.group(1))
            why = self.verify_part(chunk, path)
            if why is None:
                done.add(chunk)
                continue
            rejected = self.out / "rejected"
            rejected.mkdir(exist_ok=True)
            os.replace(path, rejected / path.name)
            print(f"sweep: {path}: {why}; moved to {rejected}/, chunk {chunk} will be recomputed",
                  file=sys.stderr)
        self._done = set(done)
        return done

    def write_chunk(self, chunk: int, rows: list[dict[str, Any]]) -> None:
        """Persist the rows of a finished chunk (atomically), then maybe refresh ``results.parquet``."""
        self.write_part(encode_part(rows, self.fingerprint, chunk))

    def write_part(self, part: EncodedPart) -> None:
        """Persist a part encoded by :func:`encode_part` (atomically), then maybe refresh
        ``results.parquet``."""
        if self._done is None:
            self.done_chunks()
        chunk, ids = part.chunk, part.run_ids
        if ids != self.run_ids.get(chunk):
            raise StoreError(f"chunk {chunk} returned run ids {_span(ids)}, expected "
                             f"{_span(self.run_ids.get(chunk, []))}")
        with atomic_write(self.part_path(chunk)) as tmp:
            tmp.write_bytes(part.data)
        self._tables.pop(chunk, None)
        self._done.add(chunk)  # type: ignore[union-attr]
        if time.monotonic() - self._last >= self._interval:
            self.consolidate()

    def table(self) -> pa.Table:
        """Every finished row (verified or written by this process), sorted by ``run_id``."""
        if self._done is None:
            self.done_chunks()
        paths = [self.part_path(c) for c in sorted(self._done)]  # type: ignore[arg-type]
        if not paths:
            return pa.table({})
        tables = []
        self._digests: dict[int, str] = {}
        for chunk, p in zip(sorted(self._done), paths, strict=True):  # type: ignore[arg-type]
            t = self._tables.get(chunk)
            if t is None:  # each part is read once: it does not change while this store owns out
                t = self._tables[chunk] = pq.read_table(p)
            with contextlib.suppress(ValueError, TypeError, KeyError):
                self._digests[chunk] = json.loads((t.schema.metadata or {})[META_KEY])["sha256"]
            tables.append(t.replace_schema_metadata(None))
        table = pa.concat_tables(tables, promote_options="default")
        return table.sort_by("run_id")

    def consolidate(self) -> Path:
        """Rewrite ``results.parquet`` from the parts (atomically)."""
        start = time.monotonic()
        path = self.out / "results.parquet"
        table = self.table()
        if table.num_columns:
            rec = {"fingerprint": self.fingerprint, "n_rows": table.num_rows,
                   "chunks": {str(c): d for c, d in sorted(self._digests.items())}}
            _atomic_write_table(table.replace_schema_metadata({RESULTS_KEY: json.dumps(rec).encode()}), path)
        self._last = time.monotonic()
        self._interval = max(self.consolidate_every, CONSOLIDATE_SHARE * (self._last - start))
        return path


def _span(ids: list[Any]) -> str:
    if not ids:
        return "[]"
    if all(isinstance(i, int) for i in ids) and ids == list(range(ids[0], ids[0] + len(ids))):
        return f"{ids[0]}-{ids[-1]}"
    return str(ids if len(ids) <= 8 else [*ids[:8], "..."])


def _read_meta(path: Path) -> dict[str, Any]:
    """``sweep.json``, or one clear :class:`StoreError` if it is not a sweep record."""
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise StoreError(f"--out: {path} is corrupt ({' '.join(str(exc).split())}); "
                         "remove it to start this sweep again, or choose another directory") from exc
    if not isinstance(meta, dict) or not isinstance(meta.get("fingerprint"), str):
        raise StoreError(f"--out: {path} is not a sweep record (no fingerprint); "
                         "remove it to start this sweep again, or choose another directory")
    return meta
