"""From an unknown rig to a stabilised pendulum: the stages of ``cartpole-mj calibrate`` (issue 22 item 3).

One workflow over the application layer (it sits above it: the rig session, the excitation and the
identification stay independent of each other, :mod:`cartpole_mj.calibrate.workflow` connects them):

1. **excite**: the safe excitation of :func:`cartpole_mj.sysid.excite.excite` (multisine cart motion,
   constant-speed plateaus, free swing) on the rig, through the rig's adapter and safety envelope
   (:func:`cartpole_mj.rig.session.open_rig`, the construction of ``cartpole-mj rig``);
2. **identify**: :func:`cartpole_mj.sysid.identify.identify` with its defaults on that recording
   (the base plant file gives what a lab measures: cart mass, length, limits), the identifiable
   combinations (:mod:`cartpole_mj.sysid.combinations`) and the fit-quality verdict;
3. **design**: the robust preset (:mod:`cartpole_mj.compose.robust`) designed on the identified plant
   (``design = "plant"``): LQR gains, the basin estimate behind the selector, the adaptive swing-up's
   plan;
4. **predict**: the closed-loop run simulated on the identified plant (MuJoCo) with the rig's envelope;
5. **run**: after a confirmation, the same scheme on the rig (:func:`cartpole_mj.rig.session.run_session`,
   the session of ``cartpole-mj rig``), and the comparison of prediction and measurement.

Every stage reads only files the earlier stages wrote into the output directory
(:data:`STAGE_FILES`), so each can be rerun alone (``--from``).
"""

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cartpole_mj.calibrate.stages import STAGE_FILES, STAGES
    from cartpole_mj.calibrate.workflow import (
        REST,
        CalibrationSettings,
        CalibrationStopped,
        calibrate,
        check_stage_inputs,
        run_config,
    )

__all__ = ["REST", "STAGES", "STAGE_FILES", "CalibrationSettings", "CalibrationStopped", "calibrate",
           "check_stage_inputs", "run_config"]


def __getattr__(name: str) -> Any:
    """A name's module on first use (PEP 562): the stages (:mod:`.stages`) without the workflow, which
    imports numpy and the records (``cartpole-mj calibrate --help`` needs only the stages' names)."""
    if name in ("STAGES", "STAGE_FILES"):
        from cartpole_mj.calibrate import stages as module
    elif name in __all__:
        from cartpole_mj.calibrate import workflow as module  # type: ignore[no-redef]
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(module, name)
    globals()[name] = value
    return value
