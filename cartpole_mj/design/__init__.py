"""Design: LQR, gain matching and condition checks, kept apart from the control laws they tune."""

from .errors import DesignError
from .lqr import THESIS_Q, THESIS_R, LQRDesign, lqr_design
from .pid_pbc import check_pid_pbc, pid_pbc_gains, pid_pbc_linear_gain
from .swingup import SwingUpCheck, check_swingup, swingup_d_lower_bound

__all__ = [
    "THESIS_Q",
    "THESIS_R",
    "DesignError",
    "LQRDesign",
    "SwingUpCheck",
    "check_pid_pbc",
    "check_swingup",
    "lqr_design",
    "pid_pbc_gains",
    "pid_pbc_linear_gain",
    "swingup_d_lower_bound",
]
