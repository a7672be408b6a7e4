"""Build the MuJoCo cart-pole from ``models/cartpole.xml`` and :class:`~cartpole_mj.core.params.PlantParams`.

Every physical parameter is applied through :class:`mujoco.MjSpec` at load time; the XML holds only
the structure. Mapping of the thesis quantities onto MJCF (EQUATIONS.md sections 2-3):

* cart mass ``m_c``: explicit inertial of body ``cart``;
* pendulum mass ``m_p``: point mass at ``(0, 0, l)`` in body ``pole`` (negligible own inertia);
* hinge damping ``m_p * r1`` so the pendulum feels ``theta_ddot`` damping ``r1 / l^2`` as in the SNF;
* rail damping ``r2`` on the slider;
* velocity actuator ``force = kv (v_bar - x_c_dot)``, ctrlrange = velocity limit, forcerange = force limit;
* finite track: slider range ``[-track_half_length, track_half_length]`` (a MuJoCo joint limit);
* integrator ``implicitfast``, timestep ``timestep``.

The realism features of issue 11 (each off by default, leaving the model above unchanged bit for bit):

* dry (Coulomb) friction: ``frictionloss`` of the slider (``rail_friction`` [N]) and of the hinge
  (``hinge_friction`` [N m]); MuJoCo treats it as a friction constraint (soft, the joint sticks);
* distributed pendulum: a uniform rod of mass ``m_rod`` from the pivot to the tip mass; body ``pole``
  gets the combined mass, centre of mass ``h`` and inertia (rod ``m_rod l^2 / 12`` about its centre,
  by parallel axes), so that ``I_pivot = (m_p + m_rod / 3) l^2``; the controllers' nominal length is
  ``l_eq = I_pivot / (m h)`` (:meth:`PlantParams.nominal`);
* PI velocity loop (``inner_loop = "pi"``): a second actuator ``cart_integral`` on the slider, an
  integrator (``act_dot = v_bar``, ``act(0) = x_c(0)``) with force ``ki (act - x_c)``, i.e.
  ``ki int (v_bar - x_c_dot) dt``, added to the P actuator ``kv (v_bar - x_c_dot)``. The *sum* is
  clipped to ``force_limit`` by the slider's ``actfrcrange`` (a drive's current limit acts on the
  total command), and the plant adapters clamp the integral state ``act - x_c`` to
  ``+-force_limit / ki`` once per control period (anti-windup by integrator clamping): the one piece
  MuJoCo has no element for, because ``actrange`` bounds ``act`` absolutely, not relative to ``x_c``.
  MuJoCo 4.1's own ``pid`` / ``dcmotor`` controllers integrate a *position* error, so a velocity PI
  through them needs the integrated command as a second control input computed outside MuJoCo;
* actuation delay: every actuator reads its control from a ring buffer ``actuation_delay`` seconds
  old (``nsample = delay / timestep``, MuJoCo's ``delay``);
* measurement delay: the sensors (``theta, x_c, theta_dot, x_c_dot, force``) report the state
  ``measurement_delay`` seconds old. MuJoCo computes sensors in the forward pass at the *start* of a
  step, so ``sensordata`` after ``mj_step`` is already one timestep old: the sensors' MuJoCo
  ``delay`` is ``measurement_delay - timestep``.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import mujoco

from cartpole_mj.core.params import PlantParams

__all__ = ["INTEGRAL_ACTUATOR", "POINT_MASS_INERTIA", "SENSORS", "STICKY_FRICTION", "build_model",
           "build_spec", "delay_samples", "model_path", "sensor_samples", "structure"]

STICKY_FRICTION = [0.9999, 0.9999, 0.001, 0.5, 2.0]
"""``solimp`` of a joint's friction constraint when it has dry friction: MuJoCo's default (d = 0.9)
lets a stuck pendulum creep at ~1e-4 rad/s under gravity (10 deg release, 0.01 N m); d = 0.9999 makes
it stick (creep ~1e-7 rad/s), as a dry bearing does. docs/notes/realism.md."""
INTEGRAL_ACTUATOR = "cart_integral"
"""Name of the PI loop's integral actuator (added when ``inner_loop = "pi"``)."""
SENSORS = ("theta", "x_c", "theta_dot", "x_c_dot", "force")
"""The model's sensors, in ``sensordata`` order."""

POINT_MASS_INERTIA = 1e-9
"""Principal inertia [kg m^2] of the tip about its own centre: ~4e-8 of ``m_p l^2`` for the defaults."""


@functools.lru_cache(maxsize=1)
def model_path() -> Path:
    """Path of the MJCF file shipped with the package (a copy of the repository's ``models/``)."""
    packaged = resources.files("cartpole_mj") / "models" / "cartpole.xml"
    path = Path(str(packaged))
    if path.is_file():
        return path
    repo = Path(__file__).resolve().parents[2] / "models" / "cartpole.xml"
    if repo.is_file():
        return repo
    raise FileNotFoundError("models/cartpole.xml not found in the package or the repository")


def delay_samples(delay: float, timestep: float) -> int:
    """Timesteps in a delay (the schema has checked it is a whole multiple of the timestep)."""
    return round(delay / timestep)


def structure(params: PlantParams) -> tuple[str, int, int]:
    """What fixes the model's array sizes and the measurement path: ``(inner_loop, actuation delay,
    measurement delay)``, the delays in timesteps.

    Models of one structure differ only in values, so one :class:`mujoco.batch.Batch` can run them.
    """
    n_act = delay_samples(params.actuation_delay, params.timestep)
    n_sens = delay_samples(params.measurement_delay, params.timestep)
    return params.inner_loop, n_act, n_sens


def sensor_samples(params: PlantParams) -> tuple[int, ...]:
    """History samples of each sensor (:data:`SENSORS`) for the measurement delay ``n`` timesteps.

    The state sensors are computed in the forward pass at the start of a step, so after ``mj_step``
    they are one timestep old already: ``n - 1`` samples. The force sensor reads the force of that
    same forward pass, which acted over the step just taken (the undelayed plant reports it as the
    current force): ``n`` samples.
    """
    n = structure(params)[2]
    return (max(n - 1, 0),) * 4 + (n,)


def _set_pendulum(pole: mujoco.MjsBody, params: PlantParams) -> None:
    """Tip mass ``m_p`` at ``l`` plus a uniform rod ``m_rod`` on ``[0, l]``: mass, centre, inertia."""
    l, m_p, m_rod = params.l, params.m_p, params.m_rod
    if m_rod == 0.0:  # today's point mass, unchanged
        pole.mass = m_p
        pole.ipos = [0.0, 0.0, l]
        pole.inertia = [POINT_MASS_INERTIA] * 3
        return
    m = m_p + m_rod
    h = params.com_distance
    i_com = m_p * (l - h) ** 2 + m_rod * l * l / 12.0 + m_rod * (l / 2.0 - h) ** 2 + POINT_MASS_INERTIA
    pole.mass = m
    pole.ipos = [0.0, 0.0, h]
    pole.inertia = [i_com, i_com, POINT_MASS_INERTIA]


def _add_pi_loop(spec: mujoco.MjSpec, params: PlantParams) -> None:
    """The integral actuator, the total force limit at the slider and the total-force sensor."""
    p_act = spec.actuator("cart_velocity")
    p_act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    i_act = spec.add_actuator(name=INTEGRAL_ACTUATOR, target="slider", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    i_act.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR
    i_act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    i_act.gainprm[0] = params.ki
    i_act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    i_act.biasprm[:3] = [0.0, -params.ki, 0.0]
    i_act.ctrlrange = [-params.velocity_limit, params.velocity_limit]
    i_act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    i_act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    i_act.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
    slider = spec.joint("slider")
    slider.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
    slider.actfrcrange = [-params.force_limit, params.force_limit]
    force = spec.sensor("force")
    force.type = mujoco.mjtSensor.mjSENS_JOINTACTFRC
    force.objtype = mujoco.mjtObj.mjOBJ_JOINT
    force.objname = "slider"


@functools.lru_cache(maxsize=1)
def _template() -> mujoco.MjSpec:
    """The shipped MJCF, parsed (never modified: :func:`build_spec` edits copies)."""
    return mujoco.MjSpec.from_file(str(model_path()))


def build_spec(params: PlantParams) -> mujoco.MjSpec:
    """Return an :class:`mujoco.MjSpec` of the cart-pole with ``params`` applied (not compiled)."""
    spec = _template().copy()  # parsed once per process: a copy is a third of parsing the file
    spec.option.timestep = params.timestep
    spec.option.gravity = [0.0, 0.0, -params.g]

    cart = spec.body("cart")
    cart.mass = params.m_c
    _set_pendulum(spec.body("pole"), params)
    spec.geom("rod").fromto = [0.0, 0.0, 0.0, 0.0, 0.0, params.l]
    spec.site("tip").pos = [0.0, 0.0, params.l]

    slider = spec.joint("slider")
    slider.range = [-params.track_half_length, params.track_half_length]
    slider.damping = [params.r2, 0.0, 0.0]  # linear coefficient; no polynomial terms
    hinge = spec.joint("hinge")
    hinge.damping = [params.m_p * params.r1, 0.0, 0.0]

    rail = spec.geom("rail")
    rail.size = [params.track_half_length + 0.1, 0.01, 0.01]

    act = spec.actuator("cart_velocity")
    act.set_to_velocity(kv=params.kv)
    act.ctrlrange = [-params.velocity_limit, params.velocity_limit]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-params.force_limit, params.force_limit]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE

    if params.rail_friction:
        slider.frictionloss = params.rail_friction
        slider.solimp_friction = STICKY_FRICTION
    if params.hinge_friction:
        hinge.frictionloss = params.hinge_friction
        hinge.solimp_friction = STICKY_FRICTION
    if params.inner_loop == "pi":
        _add_pi_loop(spec, params)
    _, n_act, _ = structure(params)
    if n_act:
        for a in spec.actuators:
            a.nsample = n_act
            a.delay = n_act * params.timestep
    for name, n in zip(SENSORS, sensor_samples(params), strict=True):
        if n:
            sensor = spec.sensor(name)
            sensor.nsample = n
            sensor.delay = n * params.timestep
    return spec


def build_model(params: PlantParams | None = None) -> mujoco.MjModel:
    """Compile the cart-pole for ``params`` (defaults: :class:`PlantParams`)."""
    return build_spec(params or PlantParams()).compile()
