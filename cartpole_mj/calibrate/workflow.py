"""The stages of ``cartpole-mj calibrate`` (package docstring) and their files.

Layout of the output directory ``DIR`` (every file written whole or not at all,
:mod:`cartpole_mj.schema.files`; the files of one stage are written together, with stop signals
deferred, so a stage is either complete on disk or absent):

=================================== ========== ===============================================
file                                stage      what
=================================== ========== ===============================================
``excite/trajectory.parquet``       excite     the excitation as the rig measured it
``excite/metrics.json``             excite     its metrics (safety, real-time statistics)
``plant.toml``                      identify   the identified plant (a plant file)
``identification.json``             identify   estimates, intervals, verdict, combinations
``design.json``                     design     scheme, gains, basin, swing-up plan
``predicted/trajectory.parquet``    predict    the closed-loop run simulated on ``plant.toml``
``predicted/metrics.json``          predict    its metrics
``rig/trajectory.parquet``          run        the closed-loop run on the rig
``rig/metrics.json``                run        its metrics
``summary.json``                    (report)   what ``--json`` prints
``report.md``, ``report.png``       (report)   the comparison, predicted vs measured theta and x_c
=================================== ========== ===============================================

Rerunning a stage removes the files of the later stages first (they described another plant).

Why the robust preset: the plant is unknown until stage 2, so the scheme must not rest on hand-tuned
gates; the preset's basin selector enters the stabiliser only inside the basin certified on the
identified pendulum (with a 20-ms delay margin), its adaptive target energy corrects a swing-up that
friction makes fall short or overshoot, and it leaves the hanging rest by itself (a rig starts
there; the thesis law cannot, Assumption 4.1). The stabiliser is LQR (the largest certified basin,
:data:`cartpole_mj.compose.robust.ROBUST_STABILIZER`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cartpole_mj.calibrate.stages import OPTIONAL_FILES, STAGE_FILES, STAGES
from cartpole_mj.core import jsonsafe
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import ParameterError, PlantParams
from cartpole_mj.core.stopsignals import StopSignal, deferred, stop_reason

if TYPE_CHECKING:  # the rig session loads the composition layer (the design code): not for `--help`
    from cartpole_mj.rig.session import RigLink

__all__ = ["EXIT_POOR_MODEL", "REST", "STAGES", "STAGE_FILES", "CalibrationSettings", "CalibrationStopped",
           "calibrate", "check_stage_inputs", "run_config"]

REPORT_FILES = ("summary.json", "report.md", "report.png")
"""Files of the report (rewritten after every stage from what is on disk)."""
REST = ExplicitState(math.pi, 0.0, 0.0, 0.0)
"""Start of the closed-loop run: hanging at rest (where a rig is; the preset leaves it by itself)."""
EXIT_POOR_MODEL = 3
"""Exit status of a calibration stopped by a poor identification verdict (as ``identify``)."""
STAGE_TITLE = {"excite": "safe excitation on the rig", "identify": "identification",
                      "design": "design on the identified plant", "predict": "prediction in simulation",
                      "run": "closed-loop run on the rig"}


class CalibrationStopped(Exception):  # noqa: N818 - a stop, not an error
    """The workflow stopped before its end for a stated reason (not an input error).

    Attributes
    ----------
    stage : the stage that stopped.
    reason : one sentence for the user.
    code : the exit status the command line returns.
    """

    def __init__(self, stage: str, reason: str, code: int) -> None:
        super().__init__(f"{stage}: {reason}")
        self.stage = stage
        self.reason = reason
        self.code = code


@dataclass(frozen=True)
class CalibrationSettings:
    """Everything the stages need besides the files of the output directory.

    Attributes
    ----------
    link : the rig's address and link limits (:class:`~cartpole_mj.rig.session.RigLink`).
    base : the known plant: cart mass (the scale of the identification), pendulum length, the
        limits and track of the safety envelope, the physics timestep; the fields ``identify`` fits
        start from it.
    control_period : ``Ts`` of the rig [s] (the excitation and the run alike).
    excite_duration : length of the excitation [s].
    plateaus : add the constant-speed moves to the excitation (they separate the rail's viscous and
        dry friction; :func:`cartpole_mj.sysid.excite.plateau_moves`).
    seed : phases of the multisine.
    duration : length of the closed-loop run [s] (prediction and rig).
    accept_poor : run on the rig even after a poor identification verdict.
    base_known : ``base`` comes from a plant file of the rig (``--base-plant-file``): its ``m_c`` is a
        measured cart mass (absolute masses) and its ``l`` the measured pivot-to-tip length. Else
        both are the project's defaults, assumed: the masses, ``kv``, ``ki`` and frictions are relative
        to ``m_c = 1``, and ``l`` follows :func:`cartpole_mj.sysid.identify.length_rule` (kept at
        ``0.484 m`` while the recorded ``l_eq`` is within its reach, else fitted as an equivalent
        point mass; the output's ``length`` says which).
    """

    link: RigLink
    base: PlantParams = dataclasses.field(default_factory=PlantParams)
    control_period: float = 0.001
    excite_duration: float = 20.0
    plateaus: bool = True
    seed: int = 0
    duration: float = 15.0
    accept_poor: bool = False
    base_known: bool = False

    def check(self) -> None:
        """Every input check of the stages, before anything is sent (raises ``ParameterError``)."""
        from cartpole_mj.sysid.excite import multisine_reference

        b = self.base
        multisine_reference(self.excite_duration, self.control_period, 0.6 * b.track_half_length,
                            0.65 * b.velocity_limit, seed=self.seed, plateaus=self.plateaus)
        run_config(self, b)


def swingup_gains_for(plant: PlantParams) -> Any:
    """The thesis swing-up gains (Table 4.3) with ``KV`` raised where the identified pendulum needs it:
    the global lower bound of the denominator ``D`` of (4.11) at the preset's initial target
    ``Ebar* = 2`` is kept at least at its value on the thesis pendulum (4.02). ``D`` is ``KV`` plus a
    term of ``l, g, kE, kc, Ebar*``, so the shift is exact. Pendulums up to the thesis's (``g l`` up to
    its ``9.81 x 0.484``) keep the thesis gains; a 0.7-m pendulum gets ``KV = 25.6``, 0.9 m ``30.7``
    (with the thesis gains (4.11) fails from about 0.6 m; measured with the raised ``KV``: the robust
    preset stabilises both from the hanging rest in MuJoCo, 7.3 s and 9.6 s)."""
    from dataclasses import replace

    from cartpole_mj.compose.robust import RobustPreset
    from cartpole_mj.core.params import Physical, SwingUpGains
    from cartpole_mj.design.swingup import swingup_d_lower_bound

    gains = SwingUpGains()
    target = replace(gains, Ebar_star=RobustPreset().Ebar_star0)
    margin = swingup_d_lower_bound(target, Physical())
    d = swingup_d_lower_bound(target, plant.nominal())
    return gains if d >= margin else replace(gains, KV=gains.KV + margin - d)


def run_config(settings: CalibrationSettings, plant: PlantParams) -> Any:
    """The :class:`~cartpole_mj.compose.simulate.RunConfig` of the closed-loop run on ``plant`` (the
    identified plant): the robust preset (module docstring) designed on that plant, with the swing-up
    gains of :func:`swingup_gains_for`, from :data:`REST`."""
    from cartpole_mj.compose.simulate import RunConfig

    return RunConfig(scheme="explicit", mode="full", plant="mujoco", plant_params=plant, robust=True,
                     design_source="plant", x0=REST, duration=settings.duration,
                     control_period=settings.control_period, swingup=swingup_gains_for(plant))


def check_stage_inputs(out: Path, start: str) -> None:
    """Refuse ``--from start`` when a file of an earlier stage is missing (one error naming it)."""
    if start not in STAGES:
        raise ParameterError("--from", f"must be one of {', '.join(STAGES[1:])}, got {start!r}")
    for stage in STAGES[:STAGES.index(start)]:
        for name in STAGE_FILES[stage]:
            if not (out / name).is_file():
                raise ParameterError("--from", f"{start} needs {out / name}, written by the {stage} stage, "
                                     f"which is missing; rerun from {stage} (or from the start)")


def _safety(settings: CalibrationSettings, params: PlantParams) -> Any:
    """An armed envelope with the rig's limits (the one ``open_rig`` builds), for the prediction."""
    from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope

    link = settings.link
    env = SafetyEnvelope(SafetyConfig.for_plant(params, settings.control_period, soft_margin=link.soft_margin,
                                                stale_periods=link.stale_periods))
    env.arm()
    return env


def _write_json(path: Path, data: Any) -> None:
    from cartpole_mj.schema.files import write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, jsonsafe.dumps(data, indent=2) + "\n")


def _read_json(path: Path) -> Any:
    import json

    return json.loads(path.read_text())


def _clear_from(out: Path, stage: str) -> None:
    """Remove the files of ``stage`` and every later stage, and the report."""
    for s in STAGES[STAGES.index(stage):]:
        for name in (*STAGE_FILES[s], *OPTIONAL_FILES.get(s, ())):
            with contextlib.suppress(FileNotFoundError):
                (out / name).unlink()
    for name in REPORT_FILES:
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()


def _signal(name: str) -> StopSignal:
    import signal

    return StopSignal(signal.Signals[name].value)


def _success(m: dict[str, Any]) -> bool:
    """A run is a success when it stabilised (which excludes an end-stop contact) and no safety stop
    ended it."""
    safety = m.get("safety") or {}
    return bool(m.get("stabilized")) and not safety.get("fault")


def _identified(out: Path) -> PlantParams:
    from cartpole_mj.schema import load_plant_file

    return load_plant_file(out / "plant.toml")


# --- the stages --------------------------------------------------------------------------------------

GENTLE_TRIES = 3
"""Gentler excitations tried after one that drove the drive into its force limit (each aims below the
limit, :func:`cartpole_mj.sysid.saturation.gentler_speed`; the last is kept whatever it shows)."""
ACCEPT_PEAK = 0.85
"""A gentler excitation is kept when the drive did not saturate and its peak implied force is at most
this fraction of the estimated limit (the estimate runs low: a real margin of about 20 %)."""
SATURATED_RECORDING = "excite/saturated.parquet"
"""The first excitation when it saturated the drive: the force limit is fitted on it (stage 2)."""


def _excite_once(settings: CalibrationSettings, speed: float, accel: float, duration: float) -> Any:
    """One excitation on the rig (its own session, armed here); raises :class:`CalibrationStopped` on
    a rig that did not answer or a safety stop, and re-raises a stop signal."""
    from cartpole_mj.blocks.safety import PlantFault
    from cartpole_mj.rig.session import open_rig
    from cartpole_mj.sysid.excite import excite

    plant, safety = open_rig(settings.link, settings.base, settings.control_period)
    safety.arm()
    try:
        r = excite(settings.base, duration, settings.control_period, nudge=1.0, speed=speed,
                   seed=settings.seed, plant=plant, plateaus=settings.plateaus, safety=safety,
                   ramp_accel=accel)
    except PlantFault as exc:  # the handshake: nothing moved
        raise CalibrationStopped("excite", f"the rig did not answer: {exc}; nothing moved", 1) from exc
    if safety.stop_signal is not None:  # the loop's controlled stop is done; a partial excitation is dropped
        raise _signal(safety.stop_signal)
    if safety.fault is not None:
        raise CalibrationStopped("excite", f"safety stop at t = {safety.t_fault:.3f} s: {safety.fault}; the "
                                 "excitation is incomplete and was not kept", 1)
    return r


def _gentle_duration(settings: CalibrationSettings, speed: float, accel: float) -> float:
    """The excitation's length at a lower speed: the constant-speed moves take longer, so the
    excitation is lengthened (whole control periods) to keep its free swing at least 30 % of
    ``excite_duration`` (the multisine takes 40 % of the length, :func:`multisine_reference`)."""
    from cartpole_mj.sysid.excite import plateau_moves

    b, ts, d = settings.base, settings.control_period, settings.excite_duration
    if not settings.plateaus:
        return d
    moves = len(plateau_moves(ts, 0.6 * b.track_half_length, speed, accel=accel)) * ts
    need = (moves + 0.3 * d) / 0.6
    return d if need <= d else math.ceil(need / ts) * ts


def stage_excite(settings: CalibrationSettings, out: Path) -> dict[str, Any]:
    """Stage 1: the excitation on the rig inside the rig's envelope (armed here: the caller checked the
    arm step); writes the recording and its metrics.

    A drive that saturates (its force limit reached, :func:`cartpole_mj.sysid.saturation.drive_saturation`
    on the positions and commands) is excited again, more gently (speed and ramps scaled down so that
    the peak force aims at :data:`~cartpole_mj.sysid.saturation.GENTLE_MARGIN` of the estimated limit,
    up to :data:`GENTLE_TRIES` times): the identification is then made below the limit, where the
    PI loop's equation holds in every row, and the saturated first excitation is kept
    (:data:`SATURATED_RECORDING`) for the force limit alone. Measured on the ``pi_loop`` drive of
    ``experiments/calibrate_hidden.py``: docs/guide/rig.md."""
    from cartpole_mj.sysid.excite import PLATEAU_ACCELERATION
    from cartpole_mj.sysid.identify import SATURATION_MIN
    from cartpole_mj.sysid.saturation import drive_saturation, gentler_speed, implied_peak

    speed0 = 0.65 * settings.base.velocity_limit
    speed, accel, duration = speed0, PLATEAU_ACCELERATION, settings.excite_duration
    r = first = _excite_once(settings, speed, accel, duration)
    checks: list[dict[str, Any]] = []
    saturated: dict[str, np.ndarray] | None = None  # the first excitation's columns, if it saturated
    limit = None
    for attempt in range(GENTLE_TRIES + 1):
        cols = {c: np.asarray(r.trajectory.columns[c]) for c in ("t", "theta", "x_c", "v_bar")}
        check = drive_saturation(cols, settings.base)
        at_limit = check.saturated(SATURATION_MIN)
        if attempt == 0:
            limit = first_limit = check.force_limit
        elif not at_limit and check.plant is not None:
            # where the first run saturated its motion is the limit's: its implied force with this
            # run's start plant (below the limit: the loop's equation holds) estimates the limit; the
            # smaller of it and the first run's own estimate (which runs low) is kept
            limit = min(implied_peak(saturated, check.plant), first_limit or math.inf)
        checks.append({"speed": speed, "plateau_acceleration": accel, "duration": duration,
                       **check.as_dict(), "force_limit_estimate": limit})
        if attempt == 0:
            if not at_limit:
                break
            saturated = cols
        elif not at_limit and check.peak_force <= ACCEPT_PEAK * (limit or math.inf):
            break
        if attempt == GENTLE_TRIES:
            break
        new = gentler_speed(speed, check, None if at_limit else limit)
        accel *= new / speed
        speed = new
        duration = _gentle_duration(settings, speed, accel)
        r = _excite_once(settings, speed, accel, duration)
    m = {**r.metrics, "saturation": {"checks": checks, "kept": len(checks) - 1,
                                      "saturated_recording": SATURATED_RECORDING if saturated else None}}
    with deferred():
        (out / "excite").mkdir(parents=True, exist_ok=True)
        r.trajectory.save(out / "excite" / "trajectory.parquet")
        if saturated is not None:
            first.trajectory.save(out / SATURATED_RECORDING)
        _write_json(out / "excite" / "metrics.json", m)
    return {**m, "rows": len(r.trajectory.columns["t"])}


FORCE_NFEV = 30
"""Evaluations of the force limit's fit on the saturated excitation (one field, the rest held)."""


def _force_limit_fit(path: Path, params: PlantParams,
                     base: PlantParams) -> tuple[PlantParams, dict[str, Any]]:
    """The drive's force limit fitted alone on the excitation that saturated it (every other field
    and the delay held at ``params``, identified below the limit); returns the plant and the JSON
    note of ``structure.force_limit``."""
    from cartpole_mj.sysid.identify import identify
    from cartpole_mj.sysid.replay import load_recording
    from cartpole_mj.sysid.saturation import drive_saturation, implied_peak

    rec = load_recording(path)
    cols = {c: rec[c] for c in ("t", "theta", "x_c", "v_bar")}
    check = drive_saturation(cols, base)
    start = implied_peak(cols, params)  # the motion where the drive saturated, with the identified plant
    start_plant = dataclasses.replace(params, force_limit=float(min(start, params.force_limit)))
    try:
        res = identify([cols], start_plant, fit=("force_limit",), delay_periods=(), max_nfev=FORCE_NFEV,
                       m_c_known=True, length_known=True)
    except Exception as exc:  # keep the linear start's estimate; say so
        value = start_plant.force_limit
        why = f"the fit failed ({type(exc).__name__}): the linear start's estimate kept"
    else:
        value = res.params.force_limit
        why = f"fitted alone on it (residual {res.noise_ratio:.3g} x the noise floor)"
    how = (f"in {100 * check.share:.2g} % of the rows" if check.share > 0 else
           f"for so long that the loop's equation fails (misfit {check.misfit:.2g})")
    note = {"identified": True, "value": value, "saturation": check.share, "misfit": check.misfit,
            "source": SATURATED_RECORDING,
            "note": f"the first excitation saturated the drive {how}: the plant was identified on a "
                    f"gentler one below the limit and the force limit {why}"}
    return dataclasses.replace(params, force_limit=value), note


def stage_identify(settings: CalibrationSettings, out: Path) -> dict[str, Any]:
    """Stage 2: ``identify`` with its defaults on the excitation (``base`` = the known plant); writes
    ``plant.toml`` and ``identification.json`` (also for a poor verdict: the gate is before the run)."""
    from cartpole_mj.schema import save_plant_file
    from cartpole_mj.sysid.identify import identify
    from cartpole_mj.sysid.replay import load_recording

    rec = load_recording(out / "excite" / "trajectory.parquet")
    cols = {c: rec[c] for c in ("t", "theta", "x_c", "v_bar")}  # positions and the command: a rig's view
    try:
        res = identify([cols], settings.base, m_c_known=settings.base_known, length_known=settings.base_known)
    except ParameterError:  # an input error (the recording, the base plant): exit 2 as identify's own
        raise
    except Exception as exc:  # a numerical failure of the fit: a stated stop, not a traceback
        raise CalibrationStopped("identify", f"the identification failed ({type(exc).__name__}: "
                                 f"{' '.join(str(exc).split())}); nothing was written for this stage, "
                                 "the rig is disabled", 1) from exc
    params = res.params
    info = res.as_dict()  # combinations with 95 % intervals, scale, structure, verdict (identify's JSON)
    if (out / SATURATED_RECORDING).is_file():
        params, note = _force_limit_fit(out / SATURATED_RECORDING, params, settings.base)
        info["estimates"] = {**info["estimates"], "force_limit": params.force_limit}
        info["structure"] = {**(info.get("structure") or {}), "force_limit": note}
    with deferred():
        rec_path = out / "excite" / "trajectory.parquet"
        save_plant_file(params, out / "plant.toml",
                        comment=f"identified by cartpole-mj calibrate from {rec_path} "
                        f"(verdict: {res.verdict})")
        _write_json(out / "identification.json", info)
    return info


def _scheme_summary(config: Any) -> dict[str, Any]:
    x0 = config.x0
    return {"scheme": config.scheme, "robust": config.robust, "swingup_law": config.swingup_law,
            "design_source": config.design_source, "control_period": config.control_period,
            "duration": config.duration, "x0": list(x0)}


def stage_design(settings: CalibrationSettings, out: Path) -> dict[str, Any]:
    """Stage 3: the robust preset designed on the identified plant; writes ``design.json`` (scheme,
    nominal pendulum, LQR / PID-PBC gains (4.34)-(4.39), the basin estimate and selector levels, the
    swing-up plan: the initial target energy and its adaptation)."""
    from cartpole_mj.compose.robust import PRESET_TRACK, RobustPreset, preset_basin, resolve_stabilizer
    from cartpole_mj.compose.simulate import make_scheme
    from cartpole_mj.design.report import design_report
    from cartpole_mj.design.swingup import max_target_energy

    params = _identified(out)
    config = run_config(settings, params)
    scheme = make_scheme(config)  # the design the run uses (basin cached in the process and on disk)
    spec = config.design
    preset = RobustPreset()
    stab = resolve_stabilizer(config.swingup_law, config.scheme, config.stabilizer, config.robust)
    track = float(min(params.track_half_length, PRESET_TRACK))
    basin = preset_basin(stab, spec.physical, tuple(spec.Q), float(spec.R), params.velocity_limit,
                         params.acceleration_limit, preset, track)
    rep = design_report(spec.physical, np.diag(spec.Q), np.array([[float(spec.R)]]), config.swingup)
    sel = scheme.selector
    e0 = min(preset.Ebar_star0, max_target_energy(config.swingup, spec.physical))
    design = {"scheme": _scheme_summary(config), "stabilizer": stab,
              "nominal": dataclasses.asdict(spec.physical), "Q": list(spec.Q), "R": spec.R,
              "gains": rep,
              "basin": basin.summary(),
              "selector": {k: getattr(sel, k) for k in ("c_enter", "c_exit", "theta_max", "theta_exit")
                           if hasattr(sel, k)},
              "swingup": {"law": "thesis, adaptive target energy (robust preset)",
                          "gains": dataclasses.asdict(config.swingup), "Ebar_star0": e0,
                          "adaptation": dataclasses.asdict(preset.adaptation)}}
    with deferred():
        _write_json(out / "design.json", design)
    return design


def stage_predict(settings: CalibrationSettings, out: Path) -> dict[str, Any]:
    """Stage 4: the closed-loop run simulated on the identified plant (MuJoCo, the rig's envelope);
    writes the predicted trajectory and metrics."""
    from cartpole_mj.compose.simulate import simulate

    params = _identified(out)
    config = run_config(settings, params)
    r = simulate(config, safety=_safety(settings, params))
    m = dict(r.metrics)
    m["success"] = _success(m)
    with deferred():
        (out / "predicted").mkdir(parents=True, exist_ok=True)
        r.trajectory.save(out / "predicted" / "trajectory.parquet")
        _write_json(out / "predicted" / "metrics.json", m)
    return m


def poor_gate(settings: CalibrationSettings, out: Path) -> None:
    """Refuse the rig run after a poor identification verdict (unless ``accept_poor``)."""
    info = _read_json(out / "identification.json")
    if info.get("verdict") != "good" and not settings.accept_poor:
        ratio = info.get("noise_ratio")
        what = (f"residual {ratio:.3g} x the noise floor" if isinstance(ratio, int | float)
                else "no finite residual")
        blind = info.get("unidentifiable")
        extra = f"; unidentifiable: {', '.join(blind)}" if blind else ""
        raise CalibrationStopped("identify", f"poor identification verdict ({what}, poor above "
                                 f"{info.get('poor_ratio')} x{extra}): the identified plant is not trusted, "
                                 "so the scheme was not run on the rig (--accept-poor runs it anyway)",
                                 EXIT_POOR_MODEL)


def stage_run(settings: CalibrationSettings, out: Path, confirm: Callable[[dict[str, Any]], bool]) -> dict:
    """Stage 5: after ``confirm(predicted metrics)``, the scheme on the rig through the session of
    ``cartpole-mj rig`` (:func:`~cartpole_mj.rig.session.open_rig`, the arm step,
    :func:`~cartpole_mj.rig.session.run_session`); writes the measured trajectory and metrics (also
    after a safety stop or a stop signal: what the rig measured, with its ``stop_reason``)."""
    from cartpole_mj.blocks.safety import PlantFault
    from cartpole_mj.rig.session import open_rig, run_session

    poor_gate(settings, out)
    predicted = _read_json(out / "predicted" / "metrics.json")
    if not confirm(predicted):
        raise CalibrationStopped("run", "not confirmed: nothing moved (rerun with --from run)", 1)
    params = _identified(out)
    config = run_config(settings, params)
    plant, safety = open_rig(settings.link, params, settings.control_period)
    safety.arm()
    with deferred():  # a stop signal from here on: a controlled stop, then what was recorded is written
        try:
            result = run_session(config, plant, safety)
        except PlantFault as exc:  # before any motion (handshake)
            raise CalibrationStopped("run", f"the rig did not answer: {exc}; nothing moved", 1) from exc
        m = dict(result.metrics)
        m["success"] = _success(m)
        (out / "rig").mkdir(parents=True, exist_ok=True)
        result.trajectory.save(out / "rig" / "trajectory.parquet")
        _write_json(out / "rig" / "metrics.json", m)
    if safety.stop_signal is not None:  # after the controlled stop and the files: the signal goes on
        raise _signal(safety.stop_signal)
    return m


# --- the report --------------------------------------------------------------------------------------

_METRIC_KEYS = ("success", "stabilized", "time_to_stabilize", "switch_time", "max_abs_x_c",
                "max_abs_velocity_command", "end_stop_contacts", "stop_reason")


def _compare(out: Path) -> dict[str, Any] | None:
    """Prediction against measurement: the time to stabilise and the rms differences of theta and x_c
    over the common rows (both runs start from the same state at t = 0 with the same period)."""
    from cartpole_mj.simulation.trajectory import Trajectory

    p, r = out / "predicted" / "trajectory.parquet", out / "rig" / "trajectory.parquet"
    if not (p.is_file() and r.is_file()):
        return None
    pm, rm = _read_json(out / "predicted" / "metrics.json"), _read_json(out / "rig" / "metrics.json")
    a, b = Trajectory.load(p).columns, Trajectory.load(r).columns
    n = min(len(a["t"]), len(b["t"]))
    tp, tr = pm.get("time_to_stabilize"), rm.get("time_to_stabilize")
    return {"time_to_stabilize": {"predicted": tp, "measured": tr,
                                  "difference": None if tp is None or tr is None else tr - tp},
            "success": {"predicted": pm.get("success"), "measured": rm.get("success")},
            "rms_theta": float(np.sqrt(np.mean((a["theta"][:n] - b["theta"][:n]) ** 2))),
            "rms_x_c": float(np.sqrt(np.mean((a["x_c"][:n] - b["x_c"][:n]) ** 2))), "rows": int(n)}


def summary(settings: CalibrationSettings, out: Path, stopped: CalibrationStopped | None = None) -> dict:
    """The ``--json`` object from the files on disk: ``plant`` (the identified fields), ``combinations``,
    ``verdict``, ``design`` (stabiliser, basin level), ``predicted`` and ``rig`` (the metrics of each
    run, with ``time_to_stabilize`` and ``success``; None for a stage not run), ``comparison``,
    ``stopped`` and the files."""
    s: dict[str, Any] = {"rig_address": f"{settings.link.host}:{settings.link.port}", "out": str(out),
                         "plant": None, "combinations": None, "verdict": None, "design": None,
                         "predicted": None, "rig": None, "comparison": None}
    if (out / "identification.json").is_file():
        info = _read_json(out / "identification.json")
        s["plant"] = info.get("estimates")
        s["combinations"] = info.get("combinations")
        s["verdict"] = {k: info.get(k) for k in ("verdict", "noise_ratio", "poor_ratio", "unidentifiable")}
        s["scale"] = info.get("scale")
        s["length"] = info.get("length")
        s["structure"] = {k: (info.get("structure") or {}).get(k) for k in ("inner_loop", "actuation_delay",
                                                                             "criterion")}
        s["plant_file"] = str(out / "plant.toml")
    if (out / "design.json").is_file():
        d = _read_json(out / "design.json")
        s["design"] = {"stabilizer": d["stabilizer"], "K_lqr": d["gains"]["lqr"]["K"],
                       "basin_certified": d["basin"]["certified"], "basin_level": d["basin"]["level"],
                       "Ebar_star0": d["swingup"]["Ebar_star0"], "nominal": d["nominal"]}
    for key, sub in (("predicted", "predicted"), ("rig", "rig")):
        path = out / sub / "metrics.json"
        if path.is_file():
            s[key] = _read_json(path)
    s["comparison"] = _compare(out)
    s["stopped"] = None if stopped is None else {"stage": stopped.stage, "reason": stopped.reason}
    return s


def _figure(out: Path, path: Path) -> bool:
    """Predicted vs measured theta and x_c (the rig's run where there is one); False if no run exists."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cartpole_mj.schema.files import atomic_write
    from cartpole_mj.simulation.trajectory import Trajectory

    runs = [(label, out / sub / "trajectory.parquet", out / sub / "metrics.json", style)
            for label, sub, style in (("predicted (identified plant)", "predicted", "-"),
                                      ("measured (rig)", "rig", "--"))]
    runs = [r for r in runs if r[1].is_file()]
    if not runs:
        return False
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for i, (label, traj, metrics, style) in enumerate(runs):
        c = Trajectory.load(traj).columns
        m = _read_json(metrics)
        color = f"C{i}"
        axes[0].plot(c["t"], c["theta"], style, color=color, lw=1.2, label=label)
        axes[1].plot(c["t"], c["x_c"], style, color=color, lw=1.2)
        t_s = m.get("time_to_stabilize")
        if t_s is not None:
            for ax in axes:
                ax.axvline(t_s, color=color, lw=0.8, ls=":")
    axes[0].set_ylabel("theta [rad]")
    axes[1].set_ylabel("x_c [m]")
    axes[1].set_xlabel("t [s]  (dotted: time_to_stabilize)")
    axes[0].legend(loc="upper right")
    axes[0].set_title("cartpole-mj calibrate: predicted vs measured")
    fig.tight_layout()
    with atomic_write(path, keep_suffix=True) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return True


def _fmt(v: Any, spec: str = ".3f", unit: str = "") -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{v:{spec}}{unit}"
    return str(v)


def interval_text(c: dict[str, Any]) -> str:
    """``[low, high]`` of one combination, or ``unbounded`` (a bound that is null or infinite: the
    recording cannot tell it)."""
    ci = c.get("ci95") or [None, None]
    if any(not isinstance(b, int | float) or not math.isfinite(b) for b in ci):
        return "unbounded (not determined by the recording)"
    return f"[{ci[0]:.6g}, {ci[1]:.6g}]"


def _scale_text(s: dict[str, Any]) -> str:
    sc = s.get("scale") or {}
    if sc.get("reference") == "m_c":
        return f"m_c = {_fmt(sc.get('m_c'), 'g')} kg from the base plant file (absolute masses)"
    return f"**relative** to m_c = {_fmt(sc.get('m_c'), 'g')} kg (assumed; {sc.get('note', '')})"


def _length_text(s: dict[str, Any]) -> str:
    ln = s.get("length") or {}
    conv = ", ".join(ln.get("fixed_by_convention") or []) or "nothing"
    return (f"l = {_fmt(ln.get('l'), 'g')} m, {ln.get('source', '-')}; fixed by convention: {conv} "
            f"({ln.get('note', '')})")


def _structure_text(s: dict[str, Any]) -> str:
    st = s.get("structure") or {}
    d = st.get("actuation_delay")
    return (f"{st.get('inner_loop', '-')} loop, actuation delay "
            f"{'-' if d is None else f'{1000 * d:.3g} ms'} (chosen by {st.get('criterion', '-')})")


def _markdown(s: dict[str, Any], figure: bool) -> str:
    lines = ["# cartpole-mj calibrate report", "", f"Rig: `{s['rig_address']}`; directory `{s['out']}`.", ""]
    if s.get("stopped"):
        lines += [f"**Stopped at stage {s['stopped']['stage']}**: {s['stopped']['reason']}", ""]
    if s["plant"] is not None:
        v = s["verdict"]
        lines += ["## Identified plant", "",
                  f"Verdict: **{v['verdict']}** (residual {_fmt(v['noise_ratio'], '.3g')} x the noise floor; "
                  f"poor above {v['poor_ratio']} x). Scale: {_scale_text(s)}. Length: {_length_text(s)}. "
                  f"Structure: {_structure_text(s)}. Plant file: `plant.toml`.", "",
                  "| field | estimate |", "|---|---|"]
        lines += [f"| `{k}` | {_fmt(val, '.6g')} |" for k, val in s["plant"].items()]
        lines += ["", "| combination | value | 95 % interval | unit |", "|---|---|---|---|"]
        lines += [f"| `{k}` | {_fmt(c.get('value'), '.6g')} | {interval_text(c)} | {c.get('unit', '')} |"
                  for k, c in (s["combinations"] or {}).items()]
        lines.append("")
    if s["design"] is not None:
        d = s["design"]
        lines += ["## Design (robust preset on the identified plant)", "",
                  f"Stabiliser {d['stabilizer']}, K = [{', '.join(f'{k:.4g}' for k in d['K_lqr'])}], "
                  f"basin level {d['basin_level']:.4g} (selector enters at {d['basin_certified']:.4g}), "
                  f"swing-up target Ebar*0 = {d['Ebar_star0']:.4g} J/kg (adaptive). Details: "
                  "`design.json`.", ""]
    rows = [("success", "success", "", ""), ("time to stabilise", "time_to_stabilize", ".3f", " s"),
            ("switch time", "switch_time", ".3f", " s"), ("max \\|x_c\\|", "max_abs_x_c", ".3f", " m"),
            ("end-stop contacts", "end_stop_contacts", "d", ""), ("stop reason", "stop_reason", "", "")]
    if s["predicted"] is not None or s["rig"] is not None:
        lines += ["## Closed loop: predicted vs measured", "", "| | predicted | measured (rig) |",
                  "|---|---|---|"]
        for label, key, spec, unit in rows:
            pv = (s["predicted"] or {}).get(key)
            rv = (s["rig"] or {}).get(key)
            lines.append(f"| {label} | {_fmt(pv, spec or '', unit)} | {_fmt(rv, spec or '', unit)} |")
        c = s["comparison"]
        if c is not None:
            dt = c["time_to_stabilize"]["difference"]
            lines += ["", f"Measured minus predicted time to stabilise: {_fmt(dt, '+.3f', ' s')}; rms "
                      f"difference over {c['rows']} rows: theta {c['rms_theta']:.4g} rad, x_c "
                      f"{c['rms_x_c']:.4g} m."]
        lines.append("")
    if figure:
        lines += ["![predicted vs measured theta and x_c](report.png)", ""]
    return "\n".join(lines)


def write_report(settings: CalibrationSettings, out: Path, stopped: CalibrationStopped | None = None) -> dict:
    """Write ``summary.json``, ``report.md`` and ``report.png`` from the files on disk; returns the
    summary."""
    from cartpole_mj.schema.files import write_text

    with deferred():
        s = summary(settings, out, stopped)
        figure = _figure(out, out / "report.png")
        _write_json(out / "summary.json", s)
        write_text(out / "report.md", _markdown(s, figure))
    return s


# --- the workflow ------------------------------------------------------------------------------------

def calibrate(settings: CalibrationSettings, out: str | Path, start: str = "excite",
              confirm: Callable[[dict[str, Any]], bool] = lambda predicted: True,
              progress: Callable[[str], None] | None = None, stop: str = "run") -> tuple[dict[str, Any], int]:
    """Run the stages from ``start`` to ``stop`` (default: the end; module docstring); returns the
    summary and the exit status (0: the rig run ended without a safety stop; 1: a safety stop, a rig
    that did not answer, or a run not confirmed; :data:`EXIT_POOR_MODEL`: stopped by a poor verdict
    before the rig run; with ``stop`` before ``run`` a poor verdict does not stop the offline stages).

    ``confirm(predicted_metrics)`` is asked before the rig run (the command line's prompt, or ``--yes``).
    ``progress(line)`` gets one line per stage. A stop signal (Ctrl-C, SIGTERM, SIGHUP) during a rig
    stage ends it in the loop's controlled stop (ramp to 0, disable); in any stage it leaves every
    file whole: the stage's files are written together or not at all, and it is re-raised.
    """
    out = Path(out)
    settings.check()
    check_stage_inputs(out, start)
    if stop not in STAGES or STAGES.index(stop) < STAGES.index(start):
        raise ParameterError("--to", f"must be one of {', '.join(STAGES[STAGES.index(start):])} (not before "
                             f"--from {start}), got {stop!r}")
    say = progress or (lambda line: None)
    stages = {"excite": lambda: stage_excite(settings, out),
              "identify": lambda: stage_identify(settings, out),
              "design": lambda: stage_design(settings, out),
              "predict": lambda: stage_predict(settings, out),
              "run": lambda: stage_run(settings, out, confirm)}
    out.mkdir(parents=True, exist_ok=True)
    with deferred():
        _clear_from(out, start)
    first = STAGES.index(start)
    code = 0
    stopped = None
    for i, stage in enumerate(STAGES[first:STAGES.index(stop) + 1], start=first + 1):
        say(f"[{i}/{len(STAGES)}] {stage}: {STAGE_TITLE[stage]} ...")
        wall = time.perf_counter()
        try:
            result = stages[stage]()
        except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: the stage's files are whole or absent
            why = stop_reason(exc)
            moving = stage in ("excite", "run")
            what = ("any motion ended in a controlled stop (ramp to 0, then disable)" if moving
                    else "nothing was moving")
            say(f"[{i}/{len(STAGES)}] {stage}: {why}; {what}")
            write_report(settings, out, CalibrationStopped(stage, why, 130))
            raise
        except CalibrationStopped as exc:
            stopped, code = exc, exc.code
            say(f"[{i}/{len(STAGES)}] {stage}: stopped: {exc.reason}")
            break
        say(f"[{i}/{len(STAGES)}] {stage}: done in {time.perf_counter() - wall:.1f} s: "
            f"{_stage_line(stage, result)}")
        if stage == "identify" and stop == "run":  # stop early: the run will refuse this model
            try:
                poor_gate(settings, out)
            except CalibrationStopped as exc:
                stopped, code = exc, exc.code
                say(f"[{i}/{len(STAGES)}] {stage}: stopped: {exc.reason}")
                break
        if stage == "run" and (result.get("safety") or {}).get("fault"):
            code = 1
    s = write_report(settings, out, stopped)
    say(f"report: {out / 'report.md'}")
    return s, code


def _stage_line(stage: str, r: dict[str, Any]) -> str:
    if stage == "excite":
        return f"{r['rows']} rows recorded, max |x_c| {r['max_abs_x_c']:.3f} m"
    if stage == "identify":
        return f"verdict {r['verdict']} (residual {r['noise_ratio']:.3g} x the noise floor)"
    if stage == "design":
        return f"{r['stabilizer']} stabiliser, basin level {r['basin']['level']:.4g}, Ebar*0 = " \
               f"{r['swingup']['Ebar_star0']:.4g}"
    t = r.get("time_to_stabilize")
    return f"success {r['success']}, time to stabilise {'never' if t is None else f'{t:.3f} s'}"
