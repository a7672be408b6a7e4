"""Static matplotlib figures laid out like the thesis figures, for side-by-side comparison.

Three layouts (panels in reading order):

``swingup`` (Fig. 4.6 / 4.7 / 4.8, implicit Fig. 6.1-6.4)
    phase portraits (theta, theta_dot), (x_p, x_p_dot), (y_p, y_p_dot) with the homoclinic orbit
    (4.6)/(6.9); theta, x_c, x_c_dot; U (4.7), Ebar - Ebar*, v_bar.
``stabilizer`` (Fig. 4.9 / 4.10, implicit Fig. 6.5-6.7)
    theta, theta_dot, x_c with x_c*; x_c_dot, v, v_bar; Hd, x_p, y_p.
``full`` (Fig. 4.13-4.14 / 6.9-6.10 / 6.11-6.12)
    phase portraits as in ``swingup``; theta, x_c with x_c*, v_bar; Ebar - Ebar*, selector mode, Hd.

Several runs (variants) are overlaid in one figure, like the thesis's simulation (blue) vs
experiment (red) plots; a dashed vertical line marks each run's first switch to the stabiliser.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cartpole_mj.blocks.selector import MODE_STABILIZE
from cartpole_mj.simulation.trajectory import Trajectory
from cartpole_mj.viz.meta import LogMeta, homoclinic_orbit, implicit_columns, phase_theta

__all__ = ["LAYOUTS", "MAX_POINTS", "experiment_figure"]

# A panel: ("phase", x column, y column) or ("time", column, y label).
_PHASES = [("phase", "theta_phase", "theta_dot"), ("phase", "x_p", "x_p_dot"), ("phase", "y_p", "y_p_dot")]
LAYOUTS: dict[str, list[tuple[str, str, str]]] = {
    "swingup": [*_PHASES,
                ("time", "theta", "theta [rad]"), ("time", "x_c", "x_c [m]"),
                ("time", "x_c_dot", "x_c_dot [m/s]"),
                ("time", "U", "U (4.7)"), ("time", "Ebar_error", "Ebar - Ebar* [J/kg]"),
                ("time", "v_bar", "v_bar [m/s]")],
    "stabilizer": [("time", "theta", "theta [rad]"), ("time", "theta_dot", "theta_dot [rad/s]"),
                   ("time", "x_c", "x_c, x_c* [m]"), ("time", "x_c_dot", "x_c_dot [m/s]"),
                   ("time", "v", "v [m/s^2]"), ("time", "v_bar", "v_bar [m/s]"),
                   ("time", "Hd", "Hd (stabiliser storage)"), ("time", "x_p", "x_p [m]"),
                   ("time", "y_p", "y_p [m]")],
    "full": [*_PHASES,
             ("time", "theta", "theta [rad]"), ("time", "x_c", "x_c, x_c* [m]"),
             ("time", "v_bar", "v_bar [m/s]"),
             ("time", "Ebar_error", "Ebar - Ebar* [J/kg]"), ("time", "mode", "mode (0 swing-up, 1 stab.)"),
             ("time", "Hd_active", "Hd (stabiliser active)")],
}
_LABELS = {"theta_phase": "theta [rad]", "theta_dot": "theta_dot [rad/s]", "x_p": "x_p [m]",
           "x_p_dot": "x_p_dot [m/s]", "y_p": "y_p [m]", "y_p_dot": "y_p_dot [m/s]"}
_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple")


MAX_POINTS = 4000
"""Lines are decimated to at most this many points (invisible at figure resolution, much faster)."""


def _columns(traj: Trajectory, meta: LogMeta) -> dict[str, np.ndarray]:
    stride = max(1, len(traj) // MAX_POINTS)
    cols = {k: np.asarray(v, dtype=float)[::stride] for k, v in traj.columns.items()}
    cols.update(implicit_columns(cols, meta.l))
    cols["theta_phase"] = phase_theta(cols["theta"], meta.phase_center)
    if "Ebar" in cols:
        cols["Ebar_error"] = cols["Ebar"] - meta.Ebar_star
    if "Hd" in cols:
        cols["Hd_active"] = np.where(cols["mode"] == MODE_STABILIZE, cols["Hd"], np.nan)
    # continuous theta, shifted by whole turns so that the initial angle lies in [-pi, pi]
    cols["theta"] = cols["theta"] - 2.0 * np.pi * np.round(cols["theta"][0] / (2.0 * np.pi))
    return cols


def _broken(x: np.ndarray, y: np.ndarray, wrap: bool) -> tuple[np.ndarray, np.ndarray]:
    """Insert NaN where a wrapped angle jumps, so the line is not drawn across the window."""
    if not wrap or x.size < 2:
        return x, y
    jumps = np.flatnonzero(np.abs(np.diff(x)) > np.pi) + 1
    return np.insert(x, jumps, np.nan), np.insert(y, jumps, np.nan)


def _switch_time(traj: Trajectory) -> float | None:
    mode = traj["mode"]
    idx = np.flatnonzero((mode[1:] == MODE_STABILIZE) & (mode[:-1] != MODE_STABILIZE)) + 1
    return float(traj["t"][idx[0]]) if idx.size else None


def experiment_figure(runs: Sequence[tuple[str, Trajectory]], layout: str, path: str | Path,
                      meta: LogMeta | None = None, title: str | None = None, dpi: int = 72,
                      palette: int | None = 64) -> Path:
    """Write the ``layout`` figure of ``runs`` (label, trajectory) to ``path`` (PNG).

    Parameters
    ----------
    runs : sequence of (str, Trajectory)
        Overlaid runs; the first sets the metadata unless ``meta`` is given.
    layout : {"swingup", "stabilizer", "full"}
        Panel layout (module docstring).
    path : str or Path
        Output ``.png``.
    meta : LogMeta, optional
        Defaults to :meth:`LogMeta.from_trajectory` of the first run.
    title : str, optional
        Figure title.
    dpi : int
        Resolution.
    palette : int or None
        Quantise the PNG to this many colours (Pillow, ships with matplotlib): about 3x smaller
        files (a 3x3 figure ~40 kB) with no visible change to line plots. ``None`` keeps RGBA.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if not runs:
        raise ValueError("no runs to plot")
    meta = meta or LogMeta.from_trajectory(runs[0][1].meta)
    panels = LAYOUTS[layout]
    fig, axes = plt.subplots(3, 3, figsize=(11.0, 7.5))
    fig.subplots_adjust(left=0.065, right=0.99, bottom=0.065, top=0.94, wspace=0.3, hspace=0.36)
    orbit = homoclinic_orbit(meta)
    for ax, (kind, a, b) in zip(axes.flat, panels, strict=True):
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.tick_params(labelsize=7)
        if kind == "phase":
            ax.plot(orbit["theta" if a == "theta_phase" else a], orbit[b], "--", color="0.35", lw=0.8,
                    label="homoclinic orbit")
            ax.set_xlabel(_LABELS[a], fontsize=8)
            ax.set_ylabel(_LABELS[b], fontsize=8)
        else:
            ax.set_xlabel("t [s]", fontsize=8)
            ax.set_ylabel(b, fontsize=8)
    for k, (label, traj) in enumerate(runs):
        cols = _columns(traj, meta)
        color = _COLORS[k % len(_COLORS)]
        t = cols["t"]
        ts = _switch_time(traj)
        for ax, (kind, a, b) in zip(axes.flat, panels, strict=True):
            if kind == "phase":
                x, y = _broken(cols[a], cols[b], a == "theta_phase")
                ax.plot(x, y, color=color, lw=0.6, label=label)
                continue
            if a not in cols:
                continue
            if a == "mode":
                ax.step(t, cols[a], where="post", color=color, lw=0.9, label=label)
            else:
                ax.plot(t, cols[a], color=color, lw=0.8, label=label)
            if a == "x_c" and k == 0:
                ax.step(t, cols["x_c_ref"], where="post", color="0.4", lw=0.8, ls=":", label="x_c*")
            if ts is not None:
                ax.axvline(ts, color=color, lw=0.6, ls="--")
    t_end = max(float(traj["t"][-1]) for _, traj in runs)
    for ax, (kind, a, _) in zip(axes.flat, panels, strict=True):
        if kind == "time":
            ax.set_xlim(0.0, t_end)
        if ax is axes.flat[0] or a == "x_c":
            ax.legend(fontsize=6, loc="best")
    fig.suptitle(title or meta.title, fontsize=10)
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    if palette:
        from PIL import Image

        with Image.open(path) as img:
            quantised = img.convert("RGB").quantize(colors=palette, method=Image.Quantize.MEDIANCUT)
        quantised.save(path, optimize=True)
    return path
