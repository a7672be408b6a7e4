"""A stored family of optimal swing-up plans, shipped with the package: the warm starts of the
``optimal`` law's design (issue 25, item 3).

Designing the iLQR plan from the sine warm starts takes 85 iterations on the default plant (about
6 s of CPU) and 50-200 on other plants (30-130 s: the open-loop replay of another plant's inputs
drifts off its trajectory, the swing-up being unstable). A plan of a nearby plant *tracked* on the
new plant (:func:`cartpole_mj.design.trajopt.tracked_guess`) starts the optimiser next to an
optimum instead. The family holds such plans: for each member its plant (the fields that differ
from :class:`~cartpole_mj.core.params.PlantParams`), the start ``x0``, the horizon, the knot and
control periods, and the plan's knot inputs; the knot states and gains the tracking needs are
recomputed from them on the member's own MuJoCo model (:func:`cartpole_mj.design.trajopt.knot_gains`),
so the file stays small and cannot disagree with the model.

:func:`reference_for` picks the member nearest a plant (:func:`distance`, over the parameters that
shape the swing-up) among those with the same ``x0``, horizon, knot period, control period and
physics timestep; on the default plant that is the default plant's own plan, so its design
converges in one or two iterations. The choice depends on the plant and the shipped file only,
never on the design cache, so a design stays a function of its own arguments.

The file is ``cartpole_mj/design/data/optimal_family.json``; ``python -m
cartpole_mj.compose.optimal_family`` regenerates it (and ``--check`` tells whether it is current:
the default members must be today's cold designs), ``tests/design/test_plan_family.py`` checks it.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cartpole_mj.core.params import PlantParams

__all__ = ["FAMILY_PATH", "Member", "distance", "load_family", "reference_for"]

FAMILY_PATH = Path(__file__).with_name("data") / "optimal_family.json"
"""The shipped family (JSON)."""


@dataclass(frozen=True)
class Member:
    """One stored plan: the plant, where it starts, its grid and its knot inputs."""

    plant: PlantParams
    x0: tuple[float, float, float, float]
    horizon: float
    knot_period: float
    control_period: float
    v: tuple[float, ...]
    """Knot inputs (the commanded cart acceleration per knot) [m/s^2]."""
    cost: float
    t_basin: float

    def to_json(self) -> dict[str, Any]:
        default = PlantParams()
        diff = {f.name: getattr(self.plant, f.name) for f in dataclasses.fields(PlantParams)
                if getattr(self.plant, f.name) != getattr(default, f.name)}
        return {"plant": diff, "x0": list(self.x0), "horizon": self.horizon, "knot_period": self.knot_period,
                "control_period": self.control_period, "cost": self.cost, "t_basin": self.t_basin,
                "v": list(self.v)}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Member:
        return cls(PlantParams(**d["plant"]), tuple(float(c) for c in d["x0"]),  # type: ignore[arg-type]
                   float(d["horizon"]), float(d["knot_period"]), float(d["control_period"]),
                   tuple(float(c) for c in d["v"]), float(d["cost"]), float(d["t_basin"]))


def _features(p: PlantParams) -> tuple[float, ...]:
    """The parameters that shape a swing-up plan, scaled so that the realistic envelope (docs/results/
    optimal_realistic.md) spans about one unit in each: the loop (P or PI, ``kv``, ``ki``), the
    actuation delay, the pendulum (tip mass, rod, joint friction), the cart mass and the force limit.
    The measurement delay does not change the plan's dynamics and is left out."""
    pi = p.inner_loop == "pi"
    return (1.0 if pi else 0.0,
            math.log(p.kv) / math.log(5.0),
            math.log(max(p.ki, 1.0)) / math.log(6.0) if pi else 0.0,
            p.actuation_delay / 0.004,
            p.m_p / 0.3,
            p.m_rod / 0.1,
            p.r1 / 0.04,
            p.m_c / 1.5,
            p.force_limit / 50.0)


def distance(a: PlantParams, b: PlantParams) -> float:
    """Euclidean distance of two plants in the scaled parameters of :func:`_features`."""
    return math.dist(_features(a), _features(b))


@functools.cache
def load_family(path: str | None = None) -> tuple[Member, ...]:
    """The members of the family file (default :data:`FAMILY_PATH`); empty if there is none."""
    f = Path(path) if path else FAMILY_PATH
    if not f.is_file():
        return ()
    data = json.loads(f.read_text())
    return tuple(Member.from_json(d) for d in data["members"])


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))


def reference_for(plant: PlantParams, x0: tuple[float, ...], horizon: float, knot_period: float,
                  control_period: float, family: tuple[Member, ...] | None = None
                  ) -> tuple[PlantParams, tuple[float, ...]] | None:
    """The ``reference`` argument of :func:`cartpole_mj.design.trajopt.design_swingup` for a design on
    ``plant``: ``(member plant, member knot inputs)`` of the nearest member (ties: the first in the
    file) with the same start, horizon, knot period, control period and physics timestep, or ``None``
    if no member matches."""
    members = load_family() if family is None else family
    ok = [m for m in members
          if len(m.x0) == len(x0) and all(_same(a, float(b)) for a, b in zip(m.x0, x0, strict=True))
          and _same(m.horizon, horizon) and _same(m.knot_period, knot_period)
          and _same(m.control_period, control_period) and _same(m.plant.timestep, plant.timestep)]
    if not ok:
        return None
    best = min(ok, key=lambda m: distance(m.plant, plant))
    return best.plant, best.v
