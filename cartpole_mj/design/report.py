"""The gains of every stabiliser for one nominal pendulum, as printed by ``cartpole-mj design``."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from cartpole_mj.core.params import Physical, SwingUpGains
from cartpole_mj.design.lqr import lqr_design
from cartpole_mj.design.pid_pbc import pid_pbc_gains
from cartpole_mj.design.swingup import check_swingup
from cartpole_mj.plant.snf import controllability_determinant

__all__ = ["design_report"]


def design_report(physical: Physical | None = None, Q: np.ndarray | None = None,
                  R: np.ndarray | None = None, swingup: SwingUpGains | None = None) -> dict[str, Any]:
    """LQR (4.38)/(4.39), PID-PBC by ``K_LIN = -K_LQR`` (Table 4.4) and the swing-up check (4.11).

    Keys: ``lqr: {K, poles: [[re, im] x4], P}``, ``pid_pbc: {KP, KI, KD, ke, ka, ku}``,
    ``controllability_det`` (= -g^2/l^4), ``swingup`` (D lower bound, thesis bound), ``physical``,
    ``ida_pbc: {a1, a2, Dx, Kpsi, Ku}`` (Algorithm 6.1, Table 6.2; ``Ku`` is the scalar ``k`` of
    ``Ku = k I_2``).
    """
    physical = physical or Physical()
    d = lqr_design(physical, Q, R)
    pid = pid_pbc_gains(d.K, physical)
    sw = check_swingup(swingup or SwingUpGains(), physical)
    return {
        "physical": asdict(physical),
        "lqr": {
            "K": [float(k) for k in d.K.ravel()],
            "poles": [[float(p.real), float(p.imag)] for p in d.poles],
            "P": d.P.tolist(),
        },
        "pid_pbc": asdict(pid),
        "ida_pbc": _ida_pbc_entry(d.K, physical),
        "controllability_det": controllability_determinant(physical),
        "swingup": {
            "D_lower_bound": sw.d_lower_bound,
            "thesis_sufficient_bound": {"KV": (swingup or SwingUpGains()).KV, "rhs": sw.thesis_bound_rhs,
                                        "holds": sw.thesis_bound_holds},
        },
    }


def _ida_pbc_entry(K: np.ndarray, physical: Physical) -> dict[str, float]:
    """``{a1, a2, Dx, Kpsi, Ku}`` of Algorithm 6.1; ``Ku`` is the scalar ``k`` of ``Ku = k I_2``."""
    from cartpole_mj.design.ida_pbc import ida_pbc_gains

    ida = ida_pbc_gains(K, physical)
    return {"a1": ida.a1, "a2": ida.a2, "Dx": ida.Dx, "Kpsi": ida.Kpsi, "Ku": ida.k}
