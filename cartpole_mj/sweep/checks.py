"""The design check of every scenario of a sweep, before it runs (issue 23).

:func:`design_checks` applies :func:`cartpole_mj.compose.design_check.design_check` to each scenario
(its true plant, period, duration, law, and the row's ``delay_ms`` as a delay outside the plant);
:func:`check_columns` gives the two row columns ``design_check`` (``ok`` / ``warning`` /
``infeasible``) and ``design_check_reason``; :func:`summary_line` the line ``cartpole-mj sweep``
prints before the runs.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from cartpole_mj.compose.design_check import design_check
from cartpole_mj.compose.simulate import design_plant
from cartpole_mj.design.feasibility import DesignVerdict
from cartpole_mj.sweep.spec import RunSetup, Scenario, scenario_config

__all__ = ["check_columns", "design_checks", "summary_line"]


def check_columns(setup: RunSetup | None) -> dict[str, Any]:
    """``design_check`` and ``design_check_reason`` of one scenario's setup (empty strings without one)."""
    if setup is None:
        return {"design_check": "", "design_check_reason": ""}
    verdict = design_check(setup.config, design_plant(setup.config), setup.delay_s, setup.sensors)
    return {"design_check": verdict.level, "design_check_reason": verdict.reason}


def design_checks(scenarios: Iterable[Scenario]) -> list[tuple[int, DesignVerdict]]:
    """``(run_id, verdict)`` of every scenario (scenarios that cannot be built are left out: their
    rows carry the error)."""
    out = []
    for s in scenarios:
        try:
            st = scenario_config(s.params, s.seed)
        except Exception:  # the run's row reports it
            continue
        out.append((s.run_id, design_check(st.config, design_plant(st.config), st.delay_s, st.sensors)))
    return out


def summary_line(name: str, checks: list[tuple[int, DesignVerdict]]) -> str:
    """``design check of sweep NAME: I infeasible, W warnings of N (first infeasible: run K: reason)``."""
    bad = [(i, v) for i, v in checks if v.level == "infeasible"]
    warn = [(i, v) for i, v in checks if v.level == "warning"]
    line = (f"design check of sweep {name}: {len(bad)} infeasible, {len(warn)} with warnings, of "
            f"{len(checks)} scenarios")
    if bad:
        line += f" (first infeasible: run {bad[0][0]}: {bad[0][1].reason})"
    elif warn:
        line += f" (first warning: run {warn[0][0]}: {warn[0][1].reason})"
    return line
