"""Read a ``.rrd`` back with rerun's own reader (``rerun.chunk.RrdReader``, rerun-sdk 0.41).

Used by the tests and handy for comparing recordings (e.g. a rig run with its simulation) without
the viewer: every entity's static components and its temporal rows in time order.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["read_recording"]


def read_recording(path: str | Path) -> dict[str, dict[str, Any]]:
    """Entities of the first recording in ``path``, read back with rerun's own reader.

    Returns ``{entity: {"static": {component: [values...]}, "time": ns array, component: [values...]}}``
    with the temporal rows of all chunks of an entity concatenated in time order.
    """
    from rerun.chunk import RrdReader

    store = RrdReader(Path(path)).stream().collect()
    static: dict[str, dict[str, list]] = defaultdict(dict)
    temporal: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in store.stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if not n.startswith("rerun.controls")]
        if chunk.is_static:
            for n in names:
                static[chunk.entity_path][n] = batch.column(n).to_pylist()
            continue
        for n in names:
            col = batch.column(n)
            temporal[chunk.entity_path][n].extend(
                col.cast("int64").to_pylist() if n == "time" else col.to_pylist())
    out: dict[str, dict[str, Any]] = {}
    for entity in set(static) | set(temporal):
        entry: dict[str, Any] = {"static": static.get(entity, {})}
        cols = temporal.get(entity, {})
        if "time" in cols:
            t = np.asarray(cols["time"], dtype=np.int64)
            order = np.argsort(t, kind="stable")
            entry["time"] = t[order]
            for n, vals in cols.items():
                if n != "time":
                    entry[n] = [vals[i] for i in order]
        out[entity] = entry
    return out
