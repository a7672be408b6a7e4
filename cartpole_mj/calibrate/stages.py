"""The calibration's stages and the files each writes, without numpy (``cartpole-mj calibrate --help``
lists the stages: building the parser must not import the workflow, issue 25). Re-exported by
:mod:`cartpole_mj.calibrate.workflow`."""

from __future__ import annotations

__all__ = ["OPTIONAL_FILES", "STAGES", "STAGE_FILES"]

STAGES = ("excite", "identify", "design", "predict", "run")
"""The stages in order (``--from`` takes any but the first)."""
STAGE_FILES: dict[str, tuple[str, ...]] = {
    "excite": ("excite/trajectory.parquet", "excite/metrics.json"),
    "identify": ("plant.toml", "identification.json"),
    "design": ("design.json",),
    "predict": ("predicted/trajectory.parquet", "predicted/metrics.json"),
    "run": ("rig/trajectory.parquet", "rig/metrics.json"),
}
"""Files each stage writes (relative to the output directory)."""
OPTIONAL_FILES: dict[str, tuple[str, ...]] = {"excite": ("excite/saturated.parquet",)}
"""Files a stage writes only in some runs (the excitation that saturated the drive)."""
