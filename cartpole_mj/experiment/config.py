"""TOML experiment configs (``experiments/*.toml``) -> validated
:class:`~cartpole_mj.compose.simulate.RunConfig`.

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
    swingup = "thesis"                    # optional: a swing-up law by name (default thesis)
    duration = 10.0
    x_ref = "0"                           # schedule "T:X,..." or a number
    x0 = { theta_deg = 20.0, theta_dot = 0.0 }   # missing entries: the thesis initial state

    plant_file = "rig.toml"               # optional: a plant file (relative to this config);
                                          # [plant] and the variants' plant tables override it
    [plant]                               # PlantParams fields
    r1 = 0.0

    [[variants]]                          # optional; each: label + [run] keys + tables
    label = "PID-PBC"
    stabilizer = "pid-pbc"                # plant = "snf" picks the plant kind,
                                          # plant = { r1 = 0.0 } overrides PlantParams

``swingup`` is two things, told apart by the value's type: a *string* in ``[run]`` or a variant
names the swing-up law (:data:`cartpole_mj.compose.registry.SWINGUP_LAWS`, ``swingup = "energy-pumping"``);
the top-level ``[swingup]`` *table* (or ``swingup = { ... }`` in a variant) holds the thesis law's
gains (:class:`~cartpole_mj.core.params.SwingUpGains`). An unknown law name is reported at the key it came
from (``run.swingup`` / ``variants[i].swingup``); a string at the top level is refused with the rule.

Validation is complete before anything runs: an unknown key, a value of the wrong type or out of
range, an unknown scheme/stabiliser or a failed design condition raises
:class:`ExperimentConfigError`, whose message names the file and the key (``table.key``), the key the
value came from: a ``[run]`` key inherited by a variant is reported as ``run.<key>``, a variant's own
as ``variants[i].<key>``. The file's shape is checked by
:class:`cartpole_mj.schema.documents.ExperimentDoc`, the combined values by the records of
:mod:`cartpole_mj.schema`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cartpole_mj.compose.simulate import THESIS_X0, RunConfig
from cartpole_mj.core import jsonsafe
from cartpole_mj.core.params import ParameterError, Physical, PlantParams, SelectorThresholds, SwingUpGains
from cartpole_mj.core.reference import Schedule, parse_schedule
from cartpole_mj.design.errors import DesignError
from cartpole_mj.schema import in_file, load_plant_file, read_toml
from cartpole_mj.schema.documents import ExperimentDoc, SwingUpTable, VariantTable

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

_TABLES = {"plant": PlantParams, "nominal": Physical, "swingup": SwingUpGains,
           "selector": SelectorThresholds}
_X0_ENTRIES = {"theta0": ("theta", "theta_deg"), "x_c0": ("x_c",),
               "theta_dot0": ("theta_dot", "theta_dot_deg"), "x_c_dot0": ("x_c_dot",)}
"""RunConfig's names of the initial-state entries -> the ``x0`` keys a config writes."""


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


def _x0(table: Any) -> tuple[float, float, float, float]:
    """The ``x0`` table (degrees converted) over the thesis initial state."""
    import math

    vals = table.given()
    for rad, deg in (("theta", "theta_deg"), ("theta_dot", "theta_dot_deg")):
        if deg in vals:
            vals[rad] = math.radians(vals.pop(deg))
    return THESIS_X0._replace(**vals)


def _run_kwargs(run: dict[str, Any]) -> dict[str, Any]:
    """Validated ``[run]`` keys (or a variant's) -> RunConfig arguments."""
    kwargs = dict(run)
    if "swingup" in kwargs:  # a law name (the [swingup] table of gains is not a run key)
        kwargs["swingup_law"] = kwargs.pop("swingup")
    if "design" in kwargs:  # the design source (RunConfig.design_source)
        kwargs["design_source"] = kwargs.pop("design")
    if "x0" in kwargs:
        kwargs["x0"] = _x0(kwargs["x0"])
    if "x_ref" in kwargs:
        x = kwargs["x_ref"]
        kwargs["x_ref"] = Schedule.constant(x) if isinstance(x, float) else parse_schedule(x)
    return kwargs


class _Provenance:
    """Which key of the file a RunConfig field came from: the variant's, ``[run]``'s or a table's."""

    def __init__(self, vp: str, base: dict[str, Any], own: dict[str, Any]) -> None:
        self.vp, self.base, self.own = vp, base, own

    def run_key(self, field: str) -> str:
        if field in _X0_ENTRIES:
            src, prefix = ((self.own, self.vp) if "x0" in self.own else (self.base, "run."))
            table = src.get("x0")
            given = table.given() if table is not None else {}
            entry = next((e for e in _X0_ENTRIES[field] if e in given), None)
            return f"{prefix}x0.{entry}" if entry else f"{prefix}x0"
        return f"{self.vp}{field}" if field in self.own else f"run.{field}"

    def error(self, f: str, exc: ParameterError) -> ExperimentConfigError:
        """``exc`` at the key it came from (a value given in degrees is quoted as given)."""
        key = self.run_key(exc.field)
        message = exc.message
        if key.endswith("_deg"):
            src = self.own if "x0" in self.own else self.base
            unit = "deg/s" if key.endswith("dot_deg") else "deg"
            message += f" [rad] (from {src['x0'].given()[key.rsplit('.', 1)[1]]:g} {unit})"
        return ExperimentConfigError(f, key, message)


def _tables(f: str, vp: str, doc: ExperimentDoc, variant: VariantTable,
            file_plant: PlantParams | None, plant_file: str | None) -> dict[str, Any]:
    """The records of ``[plant]``, ``[nominal]``... with the variant's tables on top."""
    out: dict[str, Any] = {}
    for name, cls in _TABLES.items():
        base_t = getattr(doc, name)
        var_t = getattr(variant, name)
        if name in ("plant", "swingup") and isinstance(var_t, str):  # the plant kind / law name: run keys
            var_t = None
        base_v = base_t.given() if base_t is not None else {}
        var_v = var_t.given() if var_t is not None else {}
        start: dict[str, Any] = {}
        if name == "plant" and file_plant is not None:
            start = {k: getattr(file_plant, k) for k in file_plant.__dataclass_fields__}
        if base_t is None and var_t is None and not start:
            continue
        try:
            out[name] = cls(**{**start, **base_v, **var_v})
        except ParameterError as exc:
            if exc.field in var_v:
                key = f"{vp}{name}.{exc.field}"
            elif exc.field in base_v or not start:
                key = f"{name}.{exc.field}"
            else:
                key = f"plant_file ({plant_file}: plant.{exc.field})"
            raise ExperimentConfigError(f, key, exc.message) from exc
    return out


def _check_design(f: str, where: _Provenance, config: RunConfig, swingup_key: str) -> None:
    """Build the scheme once (LQR design, gain matching, (4.11)) so design errors surface now."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.compose.simulate import make_scheme

    p = config.plant_params

    class _Limits:  # the plant port's only attributes make_scheme reads
        limits = CommandLimits(p.velocity_limit, p.acceleration_limit)

    try:
        make_scheme(config, _Limits())  # type: ignore[arg-type]
    except DesignError as exc:
        raise ExperimentConfigError(f, swingup_key, str(exc)) from exc
    except ParameterError as exc:
        raise ExperimentConfigError(f, where.run_key(exc.field), exc.message) from exc


def parse_experiment(data: dict[str, Any], file: str | Path = "<config>",
                     default_name: str = "experiment", root: str | Path | None = None,
                     plant_file: str | Path | None = None) -> Experiment:
    """Validate a decoded TOML document (see module docstring) into an :class:`Experiment`.

    ``root`` is the directory a ``plant_file`` is relative to (default: the current directory).
    ``plant_file`` (``cartpole-mj experiment --plant-file``) overrides the config's plant: its values
    replace the config's own ``plant_file`` and top-level ``[plant]`` table; a variant's plant table
    still applies on top (it is what the variant varies).
    """
    f = str(file)
    doc = in_file(f, ExperimentConfigError, lambda: ExperimentDoc.model_validate(data))
    file_plant = None
    if plant_file is not None:
        file_plant = load_plant_file(plant_file)  # errors name that file's key
        doc = doc.model_copy(update={"plant_file": f"--plant-file {plant_file}", "plant": None})
    elif doc.plant_file is not None:
        file_plant = load_plant_file(Path(root or ".") / doc.plant_file)  # errors name that file's key
    variants = doc.variants if doc.variants is not None else [VariantTable(label="simulation")]
    runs: list[tuple[str, RunConfig]] = []
    for i, variant in enumerate(variants):
        vp = f"variants[{i}]." if doc.variants is not None else ""
        label = variant.label if variant.label is not None else f"run {i}"
        tables = _tables(f, vp, doc, variant, file_plant, doc.plant_file)
        own = {k: v for k, v in variant.given().items()
               if (k != "label" and k not in _TABLES) or (k in ("plant", "swingup") and isinstance(v, str))}
        base = doc.run.given()
        where = _Provenance(vp, base, own)
        try:
            kwargs = {**_run_kwargs(base), **_run_kwargs(own)}
        except ParameterError as exc:  # a malformed x_ref schedule
            raise ExperimentConfigError(f, where.run_key(exc.field), exc.message) from exc
        kwargs.update({("plant_params" if name == "plant" else name): tables[name] for name in tables})
        try:
            config = RunConfig(**kwargs)
        except ParameterError as exc:
            raise where.error(f, exc) from exc
        _check_design(f, where, config,
                      f"{vp}swingup" if isinstance(variant.swingup, SwingUpTable) else "swingup")
        if any(lbl == label for lbl, _ in runs):
            raise ExperimentConfigError(f, f"{vp}label", f"duplicate label {label!r}")
        if any(_slug(lbl) == _slug(label) for lbl, _ in runs):
            raise ExperimentConfigError(f, f"{vp}label", f"label {label!r} gives the same file name "
                                        f"({_slug(label)!r}) as an earlier variant")
        runs.append((label, config))
    figure = doc.figure or runs[0][1].mode
    name = doc.name or default_name
    return Experiment(name=name, title=doc.title or name, thesis=doc.thesis or "",
                      thesis_result=doc.thesis_result or "", figure=figure, runs=tuple(runs))


def load_experiment(path: str | Path, plant_file: str | Path | None = None) -> Experiment:
    """Read and validate ``path`` (TOML); every error names the file and the key.

    ``plant_file`` overrides the config's plant (:func:`parse_experiment`).
    """
    path = Path(path)
    exp = parse_experiment(read_toml(path, ExperimentConfigError), path, default_name=path.stem,
                           root=path.parent, plant_file=plant_file)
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
        ``progress(k, n)`` per run (forwarded to :func:`cartpole_mj.compose.simulate.simulate`).
    rrd, png : bool
        Write the rerun recordings / the figure.

    Returns
    -------
    dict
        The ``metrics.json`` content: experiment metadata and the metrics of each variant.
    """

    from cartpole_mj.compose.simulate import simulate
    from cartpole_mj.viz.meta import LogMeta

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
            from cartpole_mj.viz.rerun_log import log_trajectory

            name = f"{exp.name}.rrd" if single else f"{exp.name}_{_slug(label)}.rrd"
            log_trajectory(res.trajectory, target / name, meta=meta)
            files[f"rrd:{label}"] = name
    if png:
        from cartpole_mj.viz.figures import experiment_figure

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
    (target / "metrics.json").write_text(jsonsafe.dumps(summary, indent=2) + "\n")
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
