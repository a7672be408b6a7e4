"""Summary table and robustness maps (PNG heatmaps) of a finished sweep.

A robustness map shows, over two swept parameters, the success rate and the median switch time of
the runs in each cell (every other swept parameter and every repeat pooled into the cell). Grid
keys give one cell per value; sampled keys are binned into equal-width bins.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from cartpole_mj.simulation.outdir import atomic_write

__all__ = ["columns_of", "map_cells", "plot_map", "plot_metric", "summary_csv", "summary_lines",
           "write_maps"]

SAMPLE_BINS = 8
_UNITS = {"theta0": "theta0 [rad]", "theta_dot0": "theta_dot0 [rad/s]", "delay_ms": "delay [ms]",
          "noise_theta": "angle noise sigma [rad]", "kv": "kv [N s/m]", "m_p": "m_p [kg]",
          "m_c": "m_c [kg]", "r1": "r1 (plant)", "Ebar_star": "Ebar*"}


def columns_of(table: pa.Table) -> dict[str, np.ndarray]:
    """The table as numpy columns."""
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


def _fmt(v: float, unit: str = "") -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.3g}{unit}"


def _stats(cols: dict[str, np.ndarray], mask: np.ndarray) -> tuple[int, float, float, float]:
    n = int(mask.sum())
    if not n:
        return 0, math.nan, math.nan, math.nan
    succ = cols["success"][mask].astype(bool)
    sw = cols["switch_time"][mask].astype(float)
    st = cols["settle_time"][mask].astype(float)
    med = float(np.median(sw[np.isfinite(sw)])) if np.isfinite(sw).any() else math.nan
    meds = float(np.median(st[np.isfinite(st)])) if np.isfinite(st).any() else math.nan
    return n, float(succ.mean()), med, meds


def _finite_max(a: np.ndarray) -> float:
    """Largest finite value (NaN when every run failed: failed runs have no numbers)."""
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def summary_lines(cols: dict[str, np.ndarray], swept: tuple[str, ...], name: str) -> list[str]:
    """A plain-text summary: totals, then success per value of each grid key."""
    n = len(cols.get("run_id", []))
    if not n:
        return [f"sweep {name}: no finished runs"]
    all_mask = np.ones(n, dtype=bool)
    _, rate, med, meds = _stats(cols, all_mask)
    lines = [f"sweep {name}: {n} runs, success {rate * 100:.1f} %, median switch time "
             f"{_fmt(med, ' s')}, median settle time {_fmt(meds, ' s')}, "
             f"max |x_c| {_fmt(_finite_max(cols['max_abs_x_c']), ' m')}, "
             f"max |F| {_fmt(_finite_max(cols['max_abs_force']), ' N')}"]
    for key in swept:
        values = np.unique(cols[key])
        if len(values) > 12:
            continue
        lines.append(f"  {key:>20} | {'runs':>5} | {'success':>8} | {'switch [s]':>10} | {'settle [s]':>10}")
        for v in values:
            k, rate, med, meds = _stats(cols, cols[key] == v)
            label = v if isinstance(v, str) else f"{float(v):.4g}"
            lines.append(f"  {label:>20} | {k:5d} | {rate * 100:7.1f}% | {_fmt(med):>10} | {_fmt(meds):>10}")
    return lines


def _axis(values: np.ndarray, gridded: bool) -> tuple[np.ndarray, list[str]]:
    """Cell index of each run and the tick labels along one axis."""
    if gridded or len(np.unique(values)) <= SAMPLE_BINS:
        uniq = np.unique(values)
        idx = np.searchsorted(uniq, values)
        labels = [u if isinstance(u, str) else f"{float(u):.3g}" for u in uniq]
        return idx, labels
    v = values.astype(float)
    edges = np.linspace(v.min(), v.max(), SAMPLE_BINS + 1)
    idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, SAMPLE_BINS - 1)
    labels = [f"{0.5 * (a + b):.3g}" for a, b in itertools.pairwise(edges)]
    return idx, labels


def map_cells(cols: dict[str, np.ndarray], x: str, y: str, grid_keys: tuple[str, ...] = ()
              ) -> dict[str, Any]:
    """Success rate, median switch time and run count per ``(y, x)`` cell."""
    ix, xl = _axis(cols[x], x in grid_keys)
    iy, yl = _axis(cols[y], y in grid_keys)
    shape = (len(yl), len(xl))
    rate = np.full(shape, np.nan)
    switch = np.full(shape, np.nan)
    settle = np.full(shape, np.nan)
    count = np.zeros(shape, dtype=int)
    for j in range(shape[0]):
        for i in range(shape[1]):
            m = (iy == j) & (ix == i)
            k, r, med, meds = _stats(cols, m)
            count[j, i] = k
            rate[j, i], switch[j, i], settle[j, i] = r, med, meds
    return {"x": x, "y": y, "x_labels": xl, "y_labels": yl, "success": rate, "switch_time": switch,
            "settle_time": settle, "count": count}


def plot_map(cells: dict[str, Any], path: Path, title: str = "",
             overlay: Callable[[Any, Any], None] | None = None) -> Path:
    """Two heatmaps side by side (success rate, median switch time) saved as a small PNG.

    Without any switch (stabiliser-only sweeps) the second panel shows the median settle time.

    ``overlay(ax, cells)`` may draw on each axis (e.g. the selector gates of the basin study).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8), dpi=90, constrained_layout=True)
    second = ("switch_time", "median switch time [s]")
    if not np.isfinite(cells["switch_time"]).any():
        second = ("settle_time", "median settle time [s]")
    panels = (("success", "success rate", "RdYlGn", (0.0, 1.0)), (*second, "viridis", (None, None)))
    for ax, (key, label, cmap, (lo, hi)) in zip(axes, panels, strict=True):
        data = np.ma.masked_invalid(cells[key])
        im = ax.imshow(data, origin="lower", aspect="auto", cmap=cmap, vmin=lo, vmax=hi,
                       interpolation="nearest")
        fig.colorbar(im, ax=ax, label=label)
        ax.set_xticks(range(len(cells["x_labels"])), cells["x_labels"], rotation=45, fontsize=7)
        ax.set_yticks(range(len(cells["y_labels"])), cells["y_labels"], fontsize=7)
        ax.set_xlabel(_UNITS.get(cells["x"], cells["x"]))
        ax.set_ylabel(_UNITS.get(cells["y"], cells["y"]))
        if overlay is not None:
            overlay(ax, cells)
    if title:
        fig.suptitle(title, fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_write(path, keep_suffix=True) as tmp:  # a stop or a full disk: no half a PNG
            fig.savefig(tmp)
    finally:
        plt.close(fig)
    return path


def _subset(cols: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    return {k: v[mask] for k, v in cols.items()}


def plot_metric(cols: dict[str, np.ndarray], x: str, y: str, metric: str, path: Path, title: str,
                grid_keys: tuple[str, ...] = (), label: str | None = None, cmap: str = "viridis",
                vmin: float | None = None, vmax: float | None = None) -> Path:
    """One heatmap of the per-cell mean of ``metric`` (NaNs ignored) over ``x`` and ``y``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ix, xl = _axis(cols[x], x in grid_keys)
    iy, yl = _axis(cols[y], y in grid_keys)
    data = np.full((len(yl), len(xl)), np.nan)
    values = cols[metric].astype(float)
    for j in range(len(yl)):
        for i in range(len(xl)):
            v = values[(iy == j) & (ix == i)]
            v = v[np.isfinite(v)]
            if v.size:
                data[j, i] = float(v.mean())
    fig, ax = plt.subplots(figsize=(5.2, 3.8), dpi=90, constrained_layout=True)
    im = ax.imshow(np.ma.masked_invalid(data), origin="lower", aspect="auto", cmap=cmap, vmin=vmin,
                   vmax=vmax, interpolation="nearest")
    fig.colorbar(im, ax=ax, label=label or metric)
    ax.set_xticks(range(len(xl)), xl, rotation=45, fontsize=7)
    ax.set_yticks(range(len(yl)), yl, fontsize=7)
    ax.set_xlabel(_UNITS.get(x, x))
    ax.set_ylabel(_UNITS.get(y, y))
    ax.set_title(title, fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_write(path, keep_suffix=True) as tmp:  # a stop or a full disk: no half a PNG
            fig.savefig(tmp)
    finally:
        plt.close(fig)
    return path


def write_maps(cols: dict[str, np.ndarray], maps: tuple[tuple[str, str], ...], out: Path,
               grid_keys: tuple[str, ...], name: str, facet: str | None = None) -> list[Path]:
    """One PNG per map pair (and per value of ``facet``) in ``out/maps/``."""
    paths = []
    facets = [None] if facet is None else list(np.unique(cols[facet]))
    for value in facets:
        sub = cols if value is None else _subset(cols, cols[facet] == value)
        tag = "" if value is None else f"_{value}"
        what = "" if value is None else f" ({facet} = {value})"
        for x, y in maps:
            cells = map_cells(sub, x, y, grid_keys)
            paths.append(plot_map(cells, Path(out) / "maps" / f"{name}_{x}_{y}{tag}.png",
                                  f"{name}{what}: success and switch time over {x} x {y}"))
    return paths


def summary_csv(cols: dict[str, np.ndarray], keys: tuple[str, ...], path: Path) -> Path:
    """Per-combination summary of ``keys`` (runs, success rate, median switch / settle time) as CSV."""
    combos: dict[tuple[Any, ...], np.ndarray] = {}
    n = len(cols["run_id"])
    for i in range(n):
        combos.setdefault(tuple(cols[k][i] for k in keys), []).append(i)  # type: ignore[arg-type]
    lines = [",".join([*keys, "runs", "success_rate", "median_switch_time_s", "median_settle_time_s",
                       "median_max_abs_x_c_m", "median_max_abs_force_N", "reached_orbit_rate",
                       "mean_swingup_cert_violation", "mean_stabilizer_cert_violation"])]
    for combo in sorted(combos, key=lambda c: tuple(str(v) if isinstance(v, str) else float(v)
                                                     for v in c)):
        mask = np.zeros(n, dtype=bool)
        mask[combos[combo]] = True
        k, rate, med, meds = _stats(cols, mask)
        xmax = float(np.median(cols["max_abs_x_c"][mask]))
        fmax = float(np.median(cols["max_abs_force"][mask]))
        orbit = float(np.mean(cols["reached_orbit"][mask].astype(float)))
        cert = [cols[c][mask].astype(float) for c in ("swingup_cert_violation",
                                                      "stabilizer_cert_violation")]
        cert_s = [_fmt(float(np.mean(c[np.isfinite(c)]))) if np.isfinite(c).any() else "-" for c in cert]
        vals = [v if isinstance(v, str) else f"{float(v):.6g}" for v in combo]
        lines.append(",".join([*vals, str(k), f"{rate:.4f}", _fmt(med), _fmt(meds), f"{xmax:.4g}",
                               f"{fmax:.4g}", f"{orbit:.4f}", *cert_s]))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path
