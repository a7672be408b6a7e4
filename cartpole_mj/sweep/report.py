"""Summary table and robustness maps (PNG heatmaps) of a finished sweep.

The summary reports what a user of a swing-up needs (issue 23): the success rate (decided on the
plant's true state; beside it the verdict on the measured state), the time to stabilise (median,
95th percentile and max over the successful runs), the stabiliser entries per run (median, 95th
percentile, max: 1 is a clean handover), the peak ``|x_c|`` and the runs that touched an end stop.
Sweeps written before these columns existed fall back to the older ones (``n_switches_to_stabilizer``).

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
           "user_stats", "write_maps"]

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


def _quantiles(a: np.ndarray) -> tuple[float, float, float]:
    """``(median, 95th percentile, max)`` of the finite values (NaN without any)."""
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    if not a.size:
        return math.nan, math.nan, math.nan
    return float(np.median(a)), float(np.percentile(a, 95.0)), float(a.max())


def user_stats(cols: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, float]:
    """What a user needs of the runs in ``mask`` (module docstring): success rates (true and measured
    state), time to stabilise and stabiliser entries (median, p95, max; entries of finished runs only,
    failed rows carry -1), peak ``|x_c|`` (median, max) and the number of runs with an end-stop contact."""
    n = int(mask.sum())
    out: dict[str, float] = {"runs": n}
    if not n:
        return out
    succ = cols["success"][mask].astype(bool)
    out["success"] = float(succ.mean())
    sm = cols.get("success_measured")
    out["success_measured"] = float(sm[mask].astype(bool).mean()) if sm is not None else math.nan
    tts = cols.get("time_to_stabilize")
    tts = tts[mask].astype(float) if tts is not None else np.full(n, math.nan)
    out["tts_median"], out["tts_p95"], out["tts_max"] = _quantiles(np.where(succ, tts, math.nan))
    ent = cols.get("stabilizer_entries", cols.get("n_switches_to_stabilizer"))
    ent = ent[mask].astype(float) if ent is not None else np.full(n, math.nan)
    ent = np.where(ent >= 0, ent, math.nan)
    out["entries_median"], out["entries_p95"], out["entries_max"] = _quantiles(ent)
    xm = cols["max_abs_x_c"][mask].astype(float) if "max_abs_x_c" in cols else np.full(n, math.nan)
    out["x_c_median"], _, out["x_c_max"] = _quantiles(xm)
    contacts = cols.get("end_stop_contacts")
    out["end_stop_runs"] = (float(np.count_nonzero(contacts[mask].astype(float) > 0))
                            if contacts is not None else math.nan)
    return out


def _count(v: float) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.0f}"


def summary_lines(cols: dict[str, np.ndarray], swept: tuple[str, ...], name: str) -> list[str]:
    """A plain-text summary: totals, then per value of each grid key the runs, success, time to
    stabilise, stabiliser entries and end-stop contacts (:func:`user_stats`)."""
    n = len(cols.get("run_id", []))
    if not n:
        return [f"sweep {name}: no finished runs"]
    all_mask = np.ones(n, dtype=bool)
    _, rate, med, _ = _stats(cols, all_mask)
    u = user_stats(cols, all_mask)
    measured = ("" if not math.isfinite(u["success_measured"])
                else f" (on the measured state {u['success_measured'] * 100:.1f} %)")
    lines = [f"sweep {name}: {n} runs, success {rate * 100:.1f} %{measured}, time to stabilise median "
             f"{_fmt(u['tts_median'], ' s')} / p95 {_fmt(u['tts_p95'], ' s')} / max "
             f"{_fmt(u['tts_max'], ' s')}, stabiliser entries per run median {_count(u['entries_median'])} / "
             f"p95 {_fmt(u['entries_p95'])} / max {_count(u['entries_max'])}, peak |x_c| median "
             f"{_fmt(u['x_c_median'], ' m')} / max {_fmt(u['x_c_max'], ' m')}, end-stop contact in "
             f"{_count(u['end_stop_runs'])} runs, max |F| {_fmt(_finite_max(cols['max_abs_force']), ' N')}, "
             f"median first switch {_fmt(med, ' s')}"]
    for key in swept:
        values = np.unique(cols[key])
        if len(values) > 12:
            continue
        lines.append(f"  {key:>20} | {'runs':>5} | {'success':>8} | {'t_stab [s]':>10} | "
                     f"{'entries p95':>11} | {'max':>5} | {'end stop':>8}")
        for v in values:
            u = user_stats(cols, cols[key] == v)
            label = v if isinstance(v, str) else f"{float(v):.4g}"
            lines.append(f"  {label:>20} | {u['runs']:5d} | {u['success'] * 100:7.1f}% | "
                         f"{_fmt(u['tts_median']):>10} | {_fmt(u['entries_p95']):>11} | "
                         f"{_count(u['entries_max']):>5} | {_count(u['end_stop_runs']):>8}")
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
                       "mean_swingup_cert_violation", "mean_stabilizer_cert_violation",
                       "median_time_to_stabilize_s", "p95_time_to_stabilize_s", "median_stabilizer_entries",
                       "p95_stabilizer_entries", "max_stabilizer_entries", "max_abs_x_c_m", "end_stop_runs",
                       "success_rate_measured"])]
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
        u = user_stats(cols, mask)
        sm = u["success_measured"]
        lines.append(",".join([*vals, str(k), f"{rate:.4f}", _fmt(med), _fmt(meds), f"{xmax:.4g}",
                               f"{fmax:.4g}", f"{orbit:.4f}", *cert_s, _fmt(u["tts_median"]),
                               _fmt(u["tts_p95"]), _fmt(u["entries_median"]), _fmt(u["entries_p95"]),
                               _count(u["entries_max"]), _fmt(u["x_c_max"]), _count(u["end_stop_runs"]),
                               "-" if not math.isfinite(sm) else f"{sm:.4f}"]))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path
