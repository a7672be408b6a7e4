"""The identifiable combinations of a cart-pole plant.

Positions recorded under a velocity command cannot tell one overall mass scale: multiplying every
mass, ``kv``, ``ki``, ``r2``, both dry frictions and the hinge damping by the same factor leaves the
motion unchanged. What a recording determines are the ratios below (the cart's equation divided by
the total mass ``M = m_c + m_p + m_rod``, the pendulum's by its pivot inertia ``I``; PlantParams
docstring and EQUATIONS.md section 2). The pendulum shows only through ``l_eq`` and ``m h / M``; the
tip mass plus uniform rod has three numbers (``m_p, m_rod, l``) for these two, so ``mass_ratio`` is
determined only with ``l`` measured (else it holds for the convention of
:func:`cartpole_mj.sysid.identify.length_rule`); ``static_moment_per_mass`` needs no ``l``:

========================== ======================================= =========
name                       definition                              unit
========================== ======================================= =========
``l_eq``                   ``I / (m h)``, the equivalent length     m
``mass_ratio``             ``(m_p + m_rod) / m_c`` (needs ``l``)    1
``static_moment_per_mass`` ``m h / M``                              m
``kv_per_mass``            ``kv / M``                               1/s
``ki_per_mass``            ``ki / M`` (PI loop)                     1/s^2
``r2_per_mass``            ``r2 / M``                               1/s
``rail_friction_per_mass`` ``rail_friction / M``                    m/s^2
``hinge_damping_per_inertia`` ``m_p r1 / I``                        1/s
``hinge_friction_per_inertia`` ``hinge_friction / I``               1/s^2
``actuation_delay``        the drive's latency                      s
``measurement_delay``      the encoder path's latency               s
========================== ======================================= =========
"""

from __future__ import annotations

from cartpole_mj.schema.params import PlantParams

__all__ = ["COMBINATIONS", "combinations", "equivalent_point_mass", "relative_errors"]

COMBINATIONS: dict[str, str] = {
    "l_eq": "m",
    "mass_ratio": "1",
    "static_moment_per_mass": "m",
    "kv_per_mass": "1/s",
    "ki_per_mass": "1/s^2",
    "r2_per_mass": "1/s",
    "rail_friction_per_mass": "m/s^2",
    "hinge_damping_per_inertia": "1/s",
    "hinge_friction_per_inertia": "1/s^2",
    "actuation_delay": "s",
    "measurement_delay": "s",
}
"""Name -> unit of every identifiable combination, in report order."""


def combinations(params: PlantParams) -> dict[str, float]:
    """The identifiable combinations of ``params`` (module docstring), name -> value."""
    total = params.m_c + params.pendulum_mass
    inertia = params.pivot_inertia
    return {
        "l_eq": params.equivalent_length,
        "mass_ratio": params.pendulum_mass / params.m_c,
        "static_moment_per_mass": params.pendulum_mass * params.com_distance / total,
        "kv_per_mass": params.kv / total,
        "ki_per_mass": params.ki / total,
        "r2_per_mass": params.r2 / total,
        "rail_friction_per_mass": params.rail_friction / total,
        "hinge_damping_per_inertia": params.m_p * params.r1 / inertia,
        "hinge_friction_per_inertia": params.hinge_friction / inertia,
        "actuation_delay": params.actuation_delay,
        "measurement_delay": params.measurement_delay,
    }


def relative_errors(estimate: PlantParams, truth: PlantParams, *, floor: float = 1e-12) -> dict[str, float]:
    """``|c(estimate) / c(truth) - 1|`` per combination; combinations that are zero in ``truth`` give
    the absolute value of the estimate instead (``nan`` never: a zero against a zero is 0)."""
    est, ref = combinations(estimate), combinations(truth)
    out: dict[str, float] = {}
    for name, value in ref.items():
        if abs(value) > floor:
            out[name] = abs(est[name] / value - 1.0)
        else:
            out[name] = abs(est[name])
    return out


def equivalent_point_mass(params: PlantParams) -> PlantParams:
    """The point-mass pendulum (``m_rod = 0``, ``l = l_eq``) with the same motion as ``params``: the
    same ``l_eq`` and ``m h / M`` (its mass ``m' = (m h / M) m_c / (l_eq - m h / M)``), every force
    scaled by ``M' / M`` (``kv``, ``ki``, ``r2``, the rail friction, the force limit) and the hinge
    terms by ``I' / I``. Every combination but ``mass_ratio`` is unchanged: the convention of
    :func:`cartpole_mj.sysid.identify.length_rule` where ``l`` is fitted."""
    import dataclasses

    c = combinations(params)
    l_eq, gamma = c["l_eq"], c["static_moment_per_mass"]
    m = gamma * params.m_c / (l_eq - gamma)
    k = (params.m_c + m) / (params.m_c + params.pendulum_mass)
    inertia = m * l_eq * l_eq
    return dataclasses.replace(
        params, l=l_eq, m_p=m, m_rod=0.0, kv=params.kv * k, ki=params.ki * k, r2=params.r2 * k,
        rail_friction=params.rail_friction * k, force_limit=params.force_limit * k,
        r1=c["hinge_damping_per_inertia"] * inertia / m,
        hinge_friction=c["hinge_friction_per_inertia"] * inertia)
