"""The one open-loop rollout: recorded velocity commands replayed on MuJoCo plants, all at once.

Identification (:mod:`cartpole_mj.sysid.identify`, every residual evaluation of the fit) and the
held-out replay (:mod:`cartpole_mj.sysid.replay`) both run windows of a recording open loop: each
window starts from the recorded state and is driven by the recorded commands ``v_bar``. This module
is that rollout, on one :class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant` (one run per window).
"""

from __future__ import annotations

import numpy as np

from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.core.params import PlantParams

__all__ = ["START_SPEED_FRACTION", "fast_open_loop_rollout", "fast_pi_open_loop_rollout",
           "fast_rollout_supported", "open_loop_rollout", "rollout_threads"]

START_SPEED_FRACTION = 0.999
"""A start cart speed is clipped to this fraction of the velocity limit (the velocity actuator's
range: a recorded speed at the limit would start the integrator saturated)."""


def open_loop_rollout(params: list[PlantParams], control_period: float, start: ExplicitState,
                      commands: np.ndarray, integral0: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Run ``len(params)`` plants open loop and return their ``(theta, x_c)``, each ``(B, n)``.

    Parameters
    ----------
    params : list of PlantParams
        One plant per run (the windows of a recording, or the candidate plants of a fit).
    control_period : float
        ``Ts`` [s] of the recording.
    start : ExplicitState
        Start states, arrays of shape ``(B,)`` (the cart speed clipped to
        :data:`START_SPEED_FRACTION` of the velocity limit).
    commands : ndarray, shape (B, n)
        The velocity command of each run over ``n`` periods; row ``k`` of the result is the state
        measured after period ``k``. (An actuation delay of whole periods is the caller's: feed the
        commands of ``d`` periods earlier to plants without delay.)
    integral0 : ndarray, optional
        PI loop: the integral state ``act - x_c`` [m] at each start (default 0).
    """
    from cartpole_mj.plant.mujoco_batch import MuJoCoBatchPlant

    lim = params[0].velocity_limit * START_SPEED_FRACTION
    plant = MuJoCoBatchPlant(params, control_period)
    try:
        plant.reset(ExplicitState(start.theta, start.x_c, start.theta_dot,
                                  np.clip(start.x_c_dot, -lim, lim)))
        if integral0 is not None and params[0].inner_loop == "pi":
            plant.batch.bind("act")[:, 0] = np.asarray(start.x_c) + integral0
        n = commands.shape[1]
        th = np.empty((len(params), n))
        xc = np.empty((len(params), n))
        for k in range(n):
            m = plant.step(commands[:, k], commands[:, k])
            th[:, k] = m.x.theta
            xc[:, k] = m.x.x_c
    finally:
        plant.close()
    return th, xc


def rollout_threads() -> int:
    """Threads of :func:`fast_open_loop_rollout` (the cores this process may use, at most 8)."""
    import os

    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(8, n))


def fast_rollout_supported(params: PlantParams) -> bool:
    """Whether :func:`fast_open_loop_rollout` runs ``params`` (a P loop without measurement delay: the
    PI loop's anti-windup clamp acts between control periods, outside MuJoCo)."""
    return params.inner_loop == "p" and not params.measurement_delay


def fast_open_loop_rollout(params: list[PlantParams], control_period: float, start: ExplicitState,
                           commands: np.ndarray, earlier: np.ndarray | None = None, *,
                           nthread: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`open_loop_rollout` of P-loop plants in one :func:`mujoco.rollout.rollout` call.

    The same dynamics as :func:`open_loop_rollout` (each run on the compiled model of its own
    :class:`PlantParams`, the command held for one control period), run in MuJoCo's C thread pool
    instead of a Python loop over the periods. The actuation delay is applied as a shift of the
    held commands by ``d = actuation_delay / timestep`` physics steps (MuJoCo's actuator delay is a
    pure shift of the control; the models are compiled without it), so ``earlier`` must hold at least
    ``ceil(d / substeps)`` commands before the start: ``(B, L)``, the last column the period just
    before the start (the commands in flight).

    Parameters
    ----------
    params, control_period, start, commands : as :func:`open_loop_rollout` (P loop, no measurement delay).
    earlier : ndarray, shape (B, L), optional
        Commands of the ``L`` periods before the start (needed with an actuation delay).
    nthread : int, optional
        Threads (default :func:`rollout_threads`).
    """
    import dataclasses

    import mujoco
    from mujoco import rollout as mj_rollout

    from cartpole_mj.plant.model import delay_samples
    from cartpole_mj.plant.mujoco_batch import cached_model
    from cartpole_mj.plant.mujoco_plant import substeps_for

    if not all(fast_rollout_supported(p) for p in params):
        raise ValueError("fast_open_loop_rollout runs P-loop plants without measurement delay only")
    steps = {substeps_for(control_period, p.timestep) for p in params}
    delays = {delay_samples(p.actuation_delay, p.timestep) for p in params}
    if len(steps) != 1 or len(delays) != 1:
        raise ValueError("runs of one rollout need the same substeps and actuation delay")
    (s,), (d,) = steps, delays
    commands = np.asarray(commands, dtype=float)
    b, n = commands.shape
    lead = 0 if earlier is None else np.asarray(earlier).shape[1]
    if d > lead * s:
        raise ValueError(f"an actuation delay of {d} timesteps needs {-(-d // s)} earlier commands, "
                         f"got {lead}")
    if earlier is not None:
        commands = np.concatenate([np.asarray(earlier, dtype=float), commands], axis=1)
    cmds = commands
    idx = lead + (np.arange(n * s) - d) // s
    control = cmds[:, idx][:, :, None]
    models = [cached_model(dataclasses.replace(p, actuation_delay=0.0) if p.actuation_delay else p)
              for p in params]
    m0 = models[0]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(m0, spec)
    init = np.zeros((b, nstate))
    lim = params[0].velocity_limit * START_SPEED_FRACTION
    # FULLPHYSICS layout: time, qpos (slider, hinge), qvel (slider, hinge), act
    init[:, 1] = start.x_c
    init[:, 2] = start.theta
    init[:, 3] = np.clip(start.x_c_dot, -lim, lim)
    init[:, 4] = start.theta_dot
    threads = nthread or rollout_threads()
    data = [mujoco.MjData(m0) for _ in range(min(threads, b))]
    state, _ = mj_rollout.rollout(models, data, init, control)
    th = state[:, s - 1::s, 2]
    xc = state[:, s - 1::s, 1]
    return np.ascontiguousarray(th), np.ascontiguousarray(xc)


def fast_pi_open_loop_rollout(params: list[PlantParams], control_period: float, start: ExplicitState,
                              commands: np.ndarray, integral0: np.ndarray | None = None, *,
                              nthread: int | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`open_loop_rollout` of PI-loop plants, in one :func:`mujoco.rollout.rollout` call where
    the anti-windup clamp does not act.

    The PI loop's clamp of the integral ``|act - x_c| <= force_limit / ki``
    (:mod:`cartpole_mj.plant.model`) acts between control periods, outside MuJoCo, so
    :func:`open_loop_rollout` steps a batch period by period from Python. Away from saturation the
    clamp never binds (a no-op: ``np.clip`` of a value inside its bounds returns it unchanged), and the
    run is MuJoCo's alone: every run goes through one ``mujoco.rollout`` call, and only the runs whose
    integral leaves the bound at the end of some period (or that do not stay finite) are run again
    through :func:`open_loop_rollout`. The result is that of :func:`open_loop_rollout` (the same
    models, the same steps; the tests compare them).

    Parameters
    ----------
    params, control_period, start, commands, integral0 : as :func:`open_loop_rollout` (PI loop, no
        actuation or measurement delay: a delay of whole periods is the caller's shift of the commands).
    nthread : int, optional
        Threads of the rollout call (default :func:`rollout_threads`).

    Returns
    -------
    theta, x_c : ndarray, shape (B, n)
    clamped : int
        Runs that needed the clamp (run again period by period).
    """
    import mujoco
    from mujoco import rollout as mj_rollout

    from cartpole_mj.plant.mujoco_batch import cached_model
    from cartpole_mj.plant.mujoco_plant import substeps_for

    if not all(p.inner_loop == "pi" and not p.actuation_delay and not p.measurement_delay for p in params):
        raise ValueError("fast_pi_open_loop_rollout runs PI-loop plants without delays only")
    steps = {substeps_for(control_period, p.timestep) for p in params}
    if len(steps) != 1:
        raise ValueError("runs of one rollout need the same substeps")
    (s,) = steps
    commands = np.asarray(commands, dtype=float)
    b = commands.shape[0]
    models = [cached_model(p) for p in params]
    m0 = models[0]
    control = np.repeat(commands, s, axis=1)[:, :, None] * np.ones(m0.nu)  # every actuator reads v_bar
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init = np.zeros((b, mujoco.mj_stateSize(m0, spec)))
    lim = params[0].velocity_limit * START_SPEED_FRACTION
    x0 = np.broadcast_to(np.asarray(start.x_c, dtype=float), (b,))
    # FULLPHYSICS layout: time, qpos (slider, hinge), qvel (slider, hinge), act (the integral)
    init[:, 1] = x0
    init[:, 2] = start.theta
    init[:, 3] = np.clip(start.x_c_dot, -lim, lim)
    init[:, 4] = start.theta_dot
    init[:, 5] = x0 + (0.0 if integral0 is None else np.asarray(integral0, dtype=float))
    threads = nthread or rollout_threads()
    data = [mujoco.MjData(m0) for _ in range(min(threads, b))]
    state, _ = mj_rollout.rollout(models, data, init, control)
    th = np.ascontiguousarray(state[:, s - 1::s, 2])
    xc = np.ascontiguousarray(state[:, s - 1::s, 1])
    windup = np.array([p.force_limit / p.ki for p in params])
    # open_loop_rollout clips act into x_c +- windup after every period: a run whose integral never
    # leaves that band (or sits on its edge) is the same run without the clip
    e = state[:, s - 1::s, 5] - xc
    redo = np.flatnonzero(~np.all(np.abs(e) <= windup[:, None], axis=1)
                          | ~np.all(np.isfinite(th) & np.isfinite(xc), axis=1))
    if redo.size:
        pick = [params[i] for i in redo.tolist()]
        sub = ExplicitState(*(np.broadcast_to(np.asarray(c, dtype=float), (b,))[redo] for c in start))
        th[redo], xc[redo] = open_loop_rollout(pick, control_period, sub, commands[redo],
                                               None if integral0 is None else np.asarray(integral0)[redo])
    return th, xc, int(redo.size)
