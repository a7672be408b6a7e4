"""When a plant's trajectory stops belonging to the experiment: the one instability check.

Both MuJoCo plants (one run, :class:`~cartpole_mj.plant.mujoco_plant.MuJoCoPlant`; a batch,
:class:`~cartpole_mj.plant.mujoco_batch.MuJoCoBatchPlant`) and the rig emulator report a run as
invalid through :func:`instability_message`, so every engine fails the same runs with the same text:

* MuJoCo's own warnings that it found NaN/Inf or huge values in ``qpos``/``qvel``/``qacc`` and reset
  the simulation (after a reset the state is MuJoCo's default, not physics);
* an error MuJoCo raised in the simulation (``mujoco.batch.SimulationError``);
* the cart left its joint range: ``|x_c| > track_half_length + TRACK_OVERRUN``. The slider's range is
  a soft MuJoCo constraint; at the default force limit (60 N) a cart driven into a stop at 3 m/s
  penetrates it by 2.2-2.4 cm (kv 325-10 000 N s/m, m_p up to 1 kg), so a cart 10 cm beyond the stop
  went *through* it (e.g. kv = 1e7 with a 50-ms timestep ends 2.37 m out on a 1-m track).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["TRACK_OVERRUN", "instability_message"]

TRACK_OVERRUN = 0.1
"""How far [m] past the end stop the cart may be before the run counts as having left the track."""


def instability_message(warnings: Mapping[str, int], extreme_x_c: float, track_half_length: float,
                        error: str | None = None) -> str | None:
    """Why a run is invalid, or None.

    Parameters
    ----------
    warnings : mapping
        MuJoCo's bad-state warning counts by field (``{"qpos": 0, "qvel": 0, "qacc": 1}``).
    extreme_x_c : float
        Largest ``|x_c|`` seen over the run (NaN if a state was not finite).
    track_half_length : float
        Half length of the track [m].
    error : str, optional
        An error MuJoCo raised in the simulation.
    """
    reasons = []
    if error:
        reasons.append(f"MuJoCo raised an error: {error}")
    hits = [f"{label} ({n}x)" for label, n in warnings.items() if n > 0]
    if hits:
        reasons.append("MuJoCo found NaN/Inf or huge values in " + ", ".join(hits)
                       + " and reset the simulation")
    if not math.isfinite(extreme_x_c):
        reasons.append("the state became non-finite")
    elif extreme_x_c > track_half_length + TRACK_OVERRUN:
        reasons.append(f"the cart left its track: |x_c| reached {extreme_x_c:.3g} m on a track of "
                       f"+-{track_half_length:g} m (end stop overrun > {TRACK_OVERRUN:g} m)")
    if not reasons:
        return None
    return "; ".join(reasons) + ": the run is invalid (reduce the timestep, kv or the initial state)"
