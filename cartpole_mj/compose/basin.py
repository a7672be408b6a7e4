"""The region of attraction of a stabiliser *by name* (``cartpole-mj basin``, the robust preset).

The estimation procedure is :func:`cartpole_mj.analysis.basin.estimate_basin`, which takes the law
object; this module turns a stabiliser name and the LQR weights into that law and its ``P``
(:func:`stabilizer_system`) and, for ``plant="mujoco"``, supplies the sample runner on the batch engine
(:func:`mujoco_runner`, :func:`cartpole_mj.compose.simulate.simulate_batch`). The analysis names are
re-exported here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cartpole_mj.analysis.basin import (
    BASIN_PLANTS,
    LYAPUNOV_KINDS,
    BasinEstimate,
    SampleRunner,
    _draw,
    lyapunov_values,
    quadratic_form,
    singular_angle,
    theta_max_for,
)
from cartpole_mj.analysis.basin import estimate_basin as estimate_basin_of
from cartpole_mj.analysis.basin import run_samples as run_samples_of
from cartpole_mj.compose.registry import DesignSpec, stabilizer_system
from cartpole_mj.core.params import ParameterError, Physical, PlantParams

__all__ = [
    "BASIN_PLANTS",
    "LYAPUNOV_KINDS",
    "BasinEstimate",
    "SampleRunner",
    "_draw",
    "estimate_basin",
    "lyapunov_values",
    "mujoco_runner",
    "quadratic_form",
    "run_samples",
    "singular_angle",
    "stabilizer_system",
    "theta_max_for",
]


def mujoco_runner(stabilizer: str, scheme: str, params: PlantParams, nominal: Physical,
                  duration: float, control_period: float, delay_ms: float, theta_max: float,
                  P: np.ndarray) -> SampleRunner:
    """Stabiliser-only runs of ``stabilizer`` on the MuJoCo plant ``params`` through the batch engine.

    A :data:`~cartpole_mj.analysis.basin.SampleRunner`: a sample *stays inside* while ``|theta| <
    theta_max``, the cart is more than 1 mm from the track end and the state is finite; a run the
    engine refuses (it left the track, MuJoCo went unstable) has diverged.
    """
    from cartpole_mj.compose.simulate import RunConfig, simulate_batch
    from cartpole_mj.core.reference import Schedule
    from cartpole_mj.plant.sensing import wrap_plant

    def run(x0: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        configs = [RunConfig(scheme=scheme, stabilizer=stabilizer, mode="stabilizer", plant="mujoco",
                             plant_params=params, nominal=nominal, x0=tuple(float(c) for c in x0[i]),
                             duration=duration, control_period=control_period,
                             x_ref=Schedule((0.0,), (float(ref[i]),)))
                   for i in range(x0.shape[0])]

        def delayed(plant: Any, runs: list[int]) -> Any:
            return wrap_plant(plant, delay_s=[delay_ms * 1e-3] * len(runs))

        finals = np.full((4, len(configs)), np.nan)
        inside = np.zeros(len(configs), dtype=bool)
        peak = np.full((2, len(configs)), np.inf)
        for i, res in enumerate(simulate_batch(configs, delayed)):
            if isinstance(res, Exception):  # an invalid run (left the track, MuJoCo instability)
                continue
            traj = res.trajectory
            peak[1, i] = float(np.max(np.abs(traj["theta_wrapped"])))
            peak[0, i] = float(np.max(quadratic_form(P, (traj["theta_wrapped"],
                                                         traj["x_c"] - traj["x_c_ref"],
                                                         traj["theta_dot"], traj["x_c_dot"]))))
            finals[:, i] = [traj["theta"][-1], traj["x_c"][-1], traj["theta_dot"][-1],
                            traj["x_c_dot"][-1]]
            inside[i] = bool(np.all(np.abs(traj["theta_wrapped"]) < theta_max)
                             and np.all(np.abs(traj["x_c"]) < params.track_half_length - 1e-3)
                             and np.all(np.isfinite(traj["theta"])))
        return finals, inside, peak

    return run


def run_samples(law: Any, stabilizer: str, scheme: str, plant: str, params: PlantParams,
                nominal: Physical, x0: np.ndarray, ref: np.ndarray, duration: float,
                control_period: float, delay_ms: float, theta_max: float, P: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cartpole_mj.analysis.basin.run_samples` with the plant given by name."""
    runner = None if plant == "snf" else mujoco_runner(stabilizer, scheme, params, nominal, duration,
                                                        control_period, delay_ms, theta_max, P)
    return run_samples_of(law, runner, params, nominal, x0, ref, duration, control_period, delay_ms,
                          theta_max, P)


def estimate_basin(stabilizer: str = "lqr", plant: str = "snf", *, scheme: str | None = None,
                   plant_params: PlantParams | None = None, nominal: Physical | None = None,
                   lyapunov: str = "quadratic", samples: int = 256, seed: int = 0,
                   c_max: float | None = None, ref_range: float = 0.3, duration: float = 8.0,
                   control_period: float = 0.001, delay_ms: float = 0.0, margin: float = 0.8,
                   Q: tuple[float, float, float, float] = (1.0, 60.0, 1.0, 12.0), R: float = 1.0
                   ) -> BasinEstimate:
    """Estimate the region of attraction of the stabiliser ``stabilizer`` (by name).

    The law is designed on ``nominal`` (default: the plant's ``nominal()``) with the LQR weights
    ``Q, R``; ``scheme`` is the scheme whose coordinate map the law uses on MuJoCo (default:
    ``implicit`` for IDA-PBC, else ``explicit``). Every other argument is that of
    :func:`cartpole_mj.analysis.basin.estimate_basin`.
    """
    if plant not in BASIN_PLANTS:
        raise ParameterError("plant", f"must be one of {', '.join(BASIN_PLANTS)}, got {plant!r}")
    params = plant_params or PlantParams()
    nominal = nominal or params.nominal()
    law, P = stabilizer_system(stabilizer, DesignSpec(nominal, Q, R))
    scheme = scheme or ("implicit" if stabilizer == "ida-pbc" else "explicit")
    runner = None
    if plant == "mujoco":
        runner = mujoco_runner(stabilizer, scheme, params, nominal, duration, control_period, delay_ms,
                               theta_max_for(law), P)
    return estimate_basin_of(law, P, name=stabilizer, plant=plant, runner=runner, plant_params=params,
                             nominal=nominal, lyapunov=lyapunov, samples=samples, seed=seed,
                             c_max=c_max, ref_range=ref_range, duration=duration,
                             control_period=control_period, delay_ms=delay_ms, margin=margin)

