"""Visualisation: rerun logging (:mod:`.rerun_log`), its default blueprint (:mod:`.blueprint`) and
static matplotlib figures laid out like the thesis figures (:mod:`.figures`).

Everything here takes a :class:`~cartpole_mj.simulation.trajectory.Trajectory` (or its column blocks) plus
metadata, never plant objects, so the simulator and the rig log the same way.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cartpole_mj.viz.meta import LogMeta

__all__ = ["LogMeta"]


def __getattr__(name: str) -> Any:
    """:class:`LogMeta` on first use (PEP 562): :mod:`cartpole_mj.viz.web`, which the command line's
    parser imports for its options, must not import numpy and the records (issue 25)."""
    if name == "LogMeta":
        from cartpole_mj.viz.meta import LogMeta

        return LogMeta
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
