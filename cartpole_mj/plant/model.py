"""Build the MuJoCo cart-pole from ``models/cartpole.xml`` and :class:`~cartpole_mj.params.PlantParams`.

Every physical parameter is applied through :class:`mujoco.MjSpec` at load time; the XML holds only
the structure. Mapping of the thesis quantities onto MJCF (EQUATIONS.md sections 2-3):

* cart mass ``m_c``: explicit inertial of body ``cart``;
* pendulum mass ``m_p``: point mass at ``(0, 0, l)`` in body ``pole`` (negligible own inertia);
* hinge damping ``m_p * r1`` so the pendulum feels ``theta_ddot`` damping ``r1 / l^2`` as in the SNF;
* rail damping ``r2`` on the slider;
* velocity actuator ``force = kv (v_bar - x_c_dot)``, ctrlrange = velocity limit, forcerange = force limit;
* finite track: slider range ``[-track_half_length, track_half_length]`` (a MuJoCo joint limit);
* integrator ``implicitfast``, timestep ``timestep``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import mujoco

from ..params import PlantParams

__all__ = ["POINT_MASS_INERTIA", "build_model", "build_spec", "model_path"]

POINT_MASS_INERTIA = 1e-9
"""Principal inertia [kg m^2] of the tip about its own centre: ~4e-8 of ``m_p l^2`` for the defaults."""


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


def build_spec(params: PlantParams) -> mujoco.MjSpec:
    """Return an :class:`mujoco.MjSpec` of the cart-pole with ``params`` applied (not compiled)."""
    spec = mujoco.MjSpec.from_file(str(model_path()))
    spec.option.timestep = params.timestep
    spec.option.gravity = [0.0, 0.0, -params.g]

    cart = spec.body("cart")
    cart.mass = params.m_c
    pole = spec.body("pole")
    pole.mass = params.m_p
    pole.ipos = [0.0, 0.0, params.l]
    pole.inertia = [POINT_MASS_INERTIA] * 3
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
    return spec


def build_model(params: PlantParams | None = None) -> mujoco.MjModel:
    """Compile the cart-pole for ``params`` (defaults: :class:`PlantParams`)."""
    return build_spec(params or PlantParams()).compile()
