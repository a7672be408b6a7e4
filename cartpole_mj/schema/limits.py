"""The schema's limits that the command line needs to build its parser, without pydantic.

The rig limits' defaults (``--velocity-limit`` and the others print them), :data:`MAX_DURATION` (the
``--duration`` options' bound) and :data:`MAX_RUNS` (``sweep --max-runs``'s default) live
here so that building the parser imports neither pydantic nor the records (issue 25: a light command
starts in < 0.5 s); :mod:`cartpole_mj.schema.params` and :mod:`cartpole_mj.schema.documents` use and
re-export them (one value each).
"""

from __future__ import annotations

__all__ = ["ACCELERATION_LIMIT", "MAX_DURATION", "MAX_RUNS", "TRACK_HALF_LENGTH", "VELOCITY_LIMIT"]

MAX_DURATION = 3600.0
"""Longest run [s] (a 1-kHz hour is 3.6 M rows, about 0.5 GB of trajectory)."""
MAX_RUNS = 1_000_000
"""Largest sweep spec accepted by default (:func:`cartpole_mj.sweep.spec.load_spec`; ``cartpole-mj
sweep --max-runs`` raises it). In the schema, not in :mod:`cartpole_mj.sweep.spec`, so that the
command line builds its parser without importing the sweep engine."""
VELOCITY_LIMIT = 3.0
"""Default ``PlantParams.velocity_limit``: the velocity command range [m/s]."""
ACCELERATION_LIMIT = 30.0
"""Default ``PlantParams.acceleration_limit``: the bound on the virtual input v [m/s^2]."""
TRACK_HALF_LENGTH = 1.0
"""Default ``PlantParams.track_half_length``: the end stops at +-track_half_length [m]."""
