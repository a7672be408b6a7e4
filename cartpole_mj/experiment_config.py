"""TOML experiment configs (``experiments/*.toml``) -> validated :class:`~cartpole_mj.simulate.RunConfig`.

One file describes one thesis experiment (EQUATIONS.md section 11): the run, optional overrides of
the plant, nominal pendulum, swing-up gains and selector gates, and optional *variants* (e.g. PID-PBC
vs LQR in Fig. 4.9, or the explicit vs implicit scheme in Fig. 6.11-6.12), each a full run::

    name = "fig4_9_stabilizer"             # optional, default: the file stem
    title = "Stabiliser only, no damping"
    thesis = "Fig. 4.9"
    thesis_result = "converges, PID-PBC ~ LQR"
    figure = "stabilizer"                 # swingup | stabilizer | full (default from run.mode)

    [run]                                 # RunConfig fields
    mode = "stabilizer"
    duration = 10.0
    x_ref = "0"                           # schedule "T:X,..." or a number
    x0 = { theta_deg = 20.0, theta_dot = 0.0 }   # missing entries: the thesis initial state

    [plant]                               # PlantParams fields
    r1 = 0.0

    [[variants]]                          # optional; each: label + [run] keys + tables
    label = "PID-PBC"
    stabilizer = "pid-pbc"                # plant = "snf" picks the plant kind,
                                          # plant = { r1 = 0.0 } overrides PlantParams

Validation is complete before anything runs: an unknown key, a value of the wrong type or out of
range, an unknown scheme/stabiliser or a failed design condition raises
:class:`ExperimentConfigError`, whose message names the file and the key (``table.key``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from .design.errors import DesignError
from .params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from .reference import Schedule, parse_schedule
from .simulate import THESIS_X0, RunConfig

__all__ = [
    "FIGURES",
    "Experiment",
    "ExperimentConfigError",
    "gallery_markdown",
    "load_experiment",
    "orbit_summary",
    "parse_experiment",
    "run_experiment",
]

FIGURES = ("swingup", "stabilizer", "full")
"""Figure layouts of :mod:`cartpole_mj.viz.figures` (thesis Fig. 4.6/4.7, 4.9/4.10, 4.13/4.14)."""

_TOP_KEYS = {"name": str, "title": str, "thesis": str, "thesis_result": str, "figure": str,
             "run": dict, "plant": dict, "nominal": dict, "swingup": dict, "selector": dict,
             "variants": list}
_TABLES = {"plant": PlantParams, "nominal": Physical, "swingup": SwingUpGains,
           "selector": SelectorThresholds}
_RUN_KEYS = {"scheme": str, "stabilizer": str, "mode": str, "plant": str, "duration": float,
             "control_period": float, "x_ref": (str, float), "x0": dict, "Q": list, "R": float,
             "robust": bool}
_X0_KEYS = ("theta", "x_c", "theta_dot", "x_c_dot", "theta_deg", "theta_dot_deg")


class ExperimentConfigError(ParameterError):
    """Bad experiment config; ``file`` and ``key`` (``table.key``) locate the problem."""

    def __init__(self, file: str | Path, key: str, message: str) -> None:
        super().__init__(f"{file}: {key}", message)
        self.file = str(file)
        self.key = key


@dataclass(frozen=True)
class Experiment:
    """A parsed experiment: metadata and one validated run per variant."""

    name: str
    title: str
    thesis: str
    thesis_result: str
    figure: str
    runs: tuple[tuple[str, RunConfig], ...]
    path: Path | None = None

    @property
    def labels(self) -> tuple[str, ...]:
        """Variant labels, in file order."""
        return tuple(label for label, _ in self.runs)


def _type_name(t: Any) -> str:
    if isinstance(t, tuple):
        return " or ".join(_type_name(x) for x in t)
    return {str: "a string", float: "a number", dict: "a table", list: "an array"}.get(t, str(t))


def _check_type(file: str, key: str, value: Any, want: Any) -> Any:
    """``value`` converted to ``want`` (ints accepted as floats, bools never as numbers)."""
    wants = want if isinstance(want, tuple) else (want,)
    for w in wants:
        if w is float and isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise ExperimentConfigError(file, key, f"must be finite, got {value!r}")
            return float(value)
        if w is not float and isinstance(value, w):
            return value
    raise ExperimentConfigError(file, key, f"must be {_type_name(want)}, got {type(value).__name__} "
                                f"{value!r}")


def _unknown(file: str, prefix: str, table: dict[str, Any], allowed: Any) -> None:
    for key in table:
        if key not in allowed:
            raise ExperimentConfigError(file, f"{prefix}{key}",
                                        f"unknown key; allowed: {', '.join(sorted(allowed))}")


def _dataclass_table(file: str, prefix: str, cls: type, table: dict[str, Any]) -> Any:
    names = [f.name for f in fields(cls)]
    _unknown(file, prefix, table, names)
    values = {k: _check_type(file, f"{prefix}{k}", v, float) for k, v in table.items()}
    try:
        return cls(**values)
    except ParameterError as exc:
        raise ExperimentConfigError(file, f"{prefix}{exc.field}", str(exc).split(": ", 1)[-1]) from exc


def _x0(file: str, prefix: str, table: dict[str, Any]) -> tuple[float, float, float, float]:
    _unknown(file, prefix, table, _X0_KEYS)
    vals = {k: _check_type(file, f"{prefix}{k}", v, float) for k, v in table.items()}
    for rad, deg in (("theta", "theta_deg"), ("theta_dot", "theta_dot_deg")):
        if rad in vals and deg in vals:
            raise ExperimentConfigError(file, f"{prefix}{deg}", f"give either {rad} or {deg}, not both")
        if deg in vals:
            vals[rad] = math.radians(vals.pop(deg))
    return THESIS_X0._replace(**vals)


def _schedule(file: str, key: str, value: Any) -> Schedule:
    try:
        return Schedule.constant(value) if isinstance(value, float) else parse_schedule(value)
    except ParameterError as exc:
        raise ExperimentConfigError(file, key, str(exc).split(": ", 1)[-1]) from exc


def _run_kwargs(file: str, prefix: str, run: dict[str, Any]) -> dict[str, Any]:
    """``[run]`` keys (or a variant's) type-checked and converted to RunConfig arguments."""
    kwargs: dict[str, Any] = {}
    for key, value in run.items():
        full = f"{prefix}{key}"
        value = _check_type(file, full, value, _RUN_KEYS[key])
        if key == "x0":
            kwargs["x0"] = _x0(file, f"{full}.", value)
        elif key == "x_ref":
            kwargs["x_ref"] = _schedule(file, full, value)
        elif key == "Q":
            if len(value) != 4:
                raise ExperimentConfigError(file, full, f"must be 4 numbers, got {len(value)}")
            kwargs["Q"] = tuple(_check_type(file, f"{full}[{i}]", q, float) for i, q in enumerate(value))
        else:
            kwargs[key] = value
    return kwargs


def _check_design(file: str, prefix: str, config: RunConfig, variant: str = "") -> None:
    """Build the scheme once (LQR design, gain matching, (4.11)) so design errors surface now."""
    from .integrator import CommandLimits
    from .simulate import make_scheme

    p = config.plant_params

    class _Limits:  # the plant port's only attributes make_scheme reads
        limits = CommandLimits(p.velocity_limit, p.acceleration_limit)

    try:
        make_scheme(config, _Limits())  # type: ignore[arg-type]
    except DesignError as exc:
        raise ExperimentConfigError(file, f"{variant}swingup", str(exc)) from exc
    except ParameterError as exc:
        raise ExperimentConfigError(file, f"{prefix}{exc.field}", str(exc).split(": ", 1)[-1]) from exc


def parse_experiment(data: dict[str, Any], file: str | Path = "<config>",
                     default_name: str = "experiment") -> Experiment:
    """Validate a decoded TOML document (see module docstring) into an :class:`Experiment`."""
    f = str(file)
    _unknown(f, "", data, _TOP_KEYS)
    for key, want in _TOP_KEYS.items():
        if key in data:
            _check_type(f, key, data[key], want)
    run = data.get("run", {})
    _unknown(f, "run.", run, _RUN_KEYS)
    base_tables = {name: data[name] for name in _TABLES if name in data}
    variants = data.get("variants") or [{"label": "simulation"}]
    runs: list[tuple[str, RunConfig]] = []
    for i, variant in enumerate(variants):
        vp = f"variants[{i}]." if "variants" in data else ""
        _check_type(f, vp.rstrip(".") or "variants", variant, dict)
        label = _check_type(f, f"{vp}label", variant.get("label", f"run {i}"), str)
        # ``plant`` is the plant kind when a string (as in [run]) and PlantParams when a table
        vtables = {k: v for k, v in variant.items()
                   if k in _TABLES and not (k == "plant" and isinstance(v, str))}
        vrun = {k: v for k, v in variant.items() if k != "label" and k not in vtables}
        _unknown(f, vp, vrun, _RUN_KEYS)
        tables: dict[str, Any] = {}
        for name, cls in _TABLES.items():
            merged = dict(base_tables.get(name, {}))
            if name in vtables:
                merged.update(_check_type(f, f"{vp}{name}", vtables[name], dict))
            if name in base_tables or name in vtables:
                try:
                    tables[name] = _dataclass_table(f, f"{name}.", cls, merged)
                except ExperimentConfigError as exc:
                    field_name = exc.key.split(".", 1)[1]
                    if field_name in vtables.get(name, {}):  # the bad value came from the variant
                        raise ExperimentConfigError(f, f"{vp}{exc.key}",
                                                    str(exc).split(": ", 2)[-1]) from exc
                    raise
        base = _run_kwargs(f, "run.", run)
        own = _run_kwargs(f, vp, vrun)
        kwargs = {**base, **own}
        kwargs.update({("plant_params" if name == "plant" else name): tables[name] for name in tables})
        try:
            config = RunConfig(**kwargs)
        except ParameterError as exc:
            where = vp if exc.field in own else "run."
            raise ExperimentConfigError(f, f"{where}{exc.field}", str(exc).split(": ", 1)[-1]) from exc
        _check_design(f, vp or "run.", config, vp)
        if any(lbl == label for lbl, _ in runs):
            raise ExperimentConfigError(f, f"{vp}label", f"duplicate label {label!r}")
        if any(_slug(lbl) == _slug(label) for lbl, _ in runs):
            raise ExperimentConfigError(f, f"{vp}label", f"label {label!r} gives the same file name "
                                        f"({_slug(label)!r}) as an earlier variant")
        runs.append((label, config))
    figure = data.get("figure") or runs[0][1].mode
    if figure not in FIGURES:
        raise ExperimentConfigError(f, "figure", f"must be one of {', '.join(FIGURES)}, got {figure!r}")
    name = data.get("name", default_name)
    if not name or any(c in name for c in "/\\") or name.startswith("."):
        raise ExperimentConfigError(f, "name", f"must be a plain file name, got {name!r}")
    return Experiment(name=name, title=data.get("title", name), thesis=data.get("thesis", ""),
                      thesis_result=data.get("thesis_result", ""), figure=figure, runs=tuple(runs))


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate ``path`` (TOML); every error names the file and the key."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ExperimentConfigError(path, "file", "no such file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentConfigError(path, "syntax", str(exc)) from exc
    except UnicodeDecodeError as exc:
        raise ExperimentConfigError(path, "file", "not UTF-8 text") from exc
    except OSError as exc:
        raise ExperimentConfigError(path, "file", f"cannot read: {exc.strerror or exc}") from exc
    exp = parse_experiment(data, path, default_name=path.stem)
    return Experiment(**{**exp.__dict__, "path": path})


def _slug(label: str) -> str:
    out = "".join(c if c.isalnum() else "_" for c in label.lower()).strip("_")
    return "_".join(p for p in out.split("_") if p) or "run"


ORBIT_GATE_DEG = 5.0
"""The homoclinic orbit counts as reached when the pendulum comes within this angle of upright
(the selector's entry gate on ``theta``, Section 4.5)."""


def orbit_summary(traj: Any, window: float = 2.0) -> dict[str, Any]:
    """Whether a run reaches the homoclinic orbit (4.6): closest approach to upright and ``E``.

    On the orbit the mechanical energy (4.4) is ``E = 0`` and the pendulum tends to upright with
    ``theta_dot -> 0``. Reported: the smallest wrapped ``|theta|`` over the run (``reached`` when it is
    below :data:`ORBIT_GATE_DEG`), ``|theta_dot|`` at that instant (large when the pendulum passes over
    the top, i.e. its energy is above the orbit), the number of full turns, and the mean of ``E``
    over the last ``window`` seconds.
    """
    import numpy as np

    t = traj["t"]
    wrapped = np.abs(traj["theta_wrapped"])
    k = int(np.argmin(wrapped))
    closest = float(np.degrees(wrapped[k]))
    theta = traj["theta"]
    last = t >= t[-1] - window
    return {"closest_to_upright_deg": closest, "reached": closest < ORBIT_GATE_DEG,
            "theta_dot_at_closest": float(abs(traj["theta_dot"][k])),
            "full_turns": int(np.floor((np.max(theta) - np.min(theta)) / (2.0 * np.pi))),
            "E_final_mean": float(np.mean(traj["E"][last]))}


def run_experiment(exp: Experiment, out_dir: str | Path,
                   progress: Any = None, rrd: bool = True, png: bool = True) -> dict[str, Any]:
    """Run every variant of ``exp`` and write ``out_dir/<name>/``: ``metrics.json``, one ``.rrd`` per
    variant (rerun, default blueprint) and ``<name>.png`` (thesis-like figure).

    Parameters
    ----------
    exp : Experiment
        From :func:`load_experiment` (already validated).
    out_dir : str or Path
        Parent directory; ``<name>/`` is created in it after all runs succeeded.
    progress : callable, optional
        ``progress(k, n)`` per run (forwarded to :func:`cartpole_mj.simulate.simulate`).
    rrd, png : bool
        Write the rerun recordings / the figure.

    Returns
    -------
    dict
        The ``metrics.json`` content: experiment metadata and the metrics of each variant.
    """
    import json

    from .simulate import simulate
    from .viz.meta import LogMeta

    results = []
    for label, config in exp.runs:
        res = simulate(config, progress=progress)
        res.trajectory.meta["title"] = f"{exp.name}: {label}"
        results.append((label, res))
    target = Path(out_dir) / exp.name
    target.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    single = len(results) == 1
    for label, res in results:
        meta = LogMeta.from_trajectory(res.trajectory.meta)
        if rrd:
            from .viz.rerun_log import log_trajectory

            name = f"{exp.name}.rrd" if single else f"{exp.name}_{_slug(label)}.rrd"
            log_trajectory(res.trajectory, target / name, meta=meta)
            files[f"rrd:{label}"] = name
    if png:
        from .viz.figures import experiment_figure

        runs = [(label, res.trajectory) for label, res in results]
        experiment_figure(runs, exp.figure, target / f"{exp.name}.png",
                          title=f"{exp.title} ({exp.thesis})" if exp.thesis else exp.title)
        files["png"] = f"{exp.name}.png"
    summary = {
        "name": exp.name, "title": exp.title, "thesis": exp.thesis, "thesis_result": exp.thesis_result,
        "figure": exp.figure, "files": files,
        "runs": {label: {"config": res.trajectory.meta["config"], "metrics": res.metrics,
                         "orbit": orbit_summary(res.trajectory)}
                 for label, res in results},
    }
    (target / "metrics.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def gallery_markdown(summaries: list[dict[str, Any]], out_dir: str | Path, md_path: str | Path,
                     figures_dir: str | Path | None = None) -> str:
    """A Markdown table of measured results next to the thesis results, one row per run.

    Parameters
    ----------
    summaries : list of dict
        Return values of :func:`run_experiment`.
    out_dir : str or Path
        The ``--out`` directory the summaries were written to (where the PNGs are).
    md_path : str or Path
        Where the Markdown will be written (links are made relative to it).
    figures_dir : str or Path, optional
        Copy each experiment's PNG here and link the copy (e.g. ``docs/figures``).
    """
    import os
    import shutil

    md_dir = Path(md_path).resolve().parent
    lines = ["| experiment (config) | thesis | thesis result | run | switch to stabiliser | stabilised "
             "| closest to upright (abs theta_dot there) | full turns | E over the last 2 s [J/kg] "
             "| max abs v_bar [m/s] | figure |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        png = Path(out_dir) / s["name"] / s["files"]["png"] if "png" in s["files"] else None
        link = ""
        if png is not None and png.is_file():
            if figures_dir is not None:
                Path(figures_dir).mkdir(parents=True, exist_ok=True)
                png = Path(shutil.copy(png, Path(figures_dir) / png.name))
            rel = os.path.relpath(png.resolve(), md_dir)
            link = f'<a href="{rel}"><img src="{rel}" width="240" alt="{s["name"]}"></a>'
        for i, (label, run) in enumerate(s["runs"].items()):
            m, o = run["metrics"], run["orbit"]
            mode = run["config"].get("mode", "full")
            if mode != "full":
                st = f"n/a ({mode} only)"
            else:
                st = "never" if m["switch_time"] is None else f"{m['switch_time']:.3f} s"
            first = i == 0
            lines.append(
                f"| {'`' + s['name'] + '`' if first else ''} | {s['thesis'] if first else ''} "
                f"| {s['thesis_result'] if first else ''} | {label} | {st} "
                f"| {'yes' if m['stabilized'] else 'no'} "
                f"| {o['closest_to_upright_deg']:.2f} deg ({o['theta_dot_at_closest']:.2f} rad/s) "
                f"| {o['full_turns']} | {o['E_final_mean']:+.3f} | {m['max_abs_velocity_command']:.3f} "
                f"| {link if first else ''} |")
    return "\n".join(lines) + "\n"
