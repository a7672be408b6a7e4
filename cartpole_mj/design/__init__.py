"""Design: LQR, gain matching and condition checks, kept apart from the control laws they tune."""

from typing import TYPE_CHECKING, Any

from cartpole_mj.design.errors import DesignError

if TYPE_CHECKING:
    from cartpole_mj.design.ida_pbc import check_ida_pbc, ida_pbc_gains, ida_pbc_linear_gain, pid_pbc_from_ida
    from cartpole_mj.design.lqr import THESIS_Q, THESIS_R, LQRDesign, lqr_design
    from cartpole_mj.design.pid_pbc import check_pid_pbc, pid_pbc_gains, pid_pbc_linear_gain
    from cartpole_mj.design.swingup import (
        SwingUpCheck,
        check_swingup,
        max_target_energy,
        swingup_d_lower_bound,
    )

_LAZY = {
    "ida_pbc": ("check_ida_pbc", "ida_pbc_gains", "ida_pbc_linear_gain", "pid_pbc_from_ida"),
    "lqr": ("THESIS_Q", "THESIS_R", "LQRDesign", "lqr_design"),
    "pid_pbc": ("check_pid_pbc", "pid_pbc_gains", "pid_pbc_linear_gain"),
    "swingup": ("SwingUpCheck", "check_swingup", "max_target_energy", "swingup_d_lower_bound"),
}
"""Module -> names loaded on first use (:func:`__getattr__`): the LQR design imports python-control
and scipy.signal (most of a command's start-up), which ``DesignError`` alone must not pay for."""


def __getattr__(name: str) -> Any:
    import importlib

    for module, names in _LAZY.items():
        if name in names:
            value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
            globals()[name] = value
            return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "THESIS_Q",
    "THESIS_R",
    "DesignError",
    "LQRDesign",
    "SwingUpCheck",
    "check_ida_pbc",
    "check_pid_pbc",
    "check_swingup",
    "ida_pbc_gains",
    "ida_pbc_linear_gain",
    "lqr_design",
    "max_target_energy",
    "pid_pbc_from_ida",
    "pid_pbc_gains",
    "pid_pbc_linear_gain",
    "swingup_d_lower_bound",
]
