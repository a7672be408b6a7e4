"""Visualisation: rerun logging (:mod:`.rerun_log`), its default blueprint (:mod:`.blueprint`) and
static matplotlib figures laid out like the thesis figures (:mod:`.figures`).

Everything here takes a :class:`~cartpole_mj.simulation.trajectory.Trajectory` (or its column blocks) plus
metadata, never plant objects, so the simulator and the rig log the same way.
"""

from __future__ import annotations

from cartpole_mj.viz.meta import LogMeta

__all__ = ["LogMeta"]
