"""Why the single run keeps float fast paths: the one definition on (1,) arrays vs the float path.

Every block is defined once on numpy arrays (the batch engine evaluates it on ``(B,)`` arrays); the
single run and the rig evaluate the same objects on Python floats, where ``math`` and plain
comparisons are several times cheaper than numpy calls on one element. This prints, measured in one
run, the cost per control period of the integrator and of the whole scheme (selector, law,
integrator) on floats and on ``(1,)`` arrays (a stacked scheme of one run), and their ratio.

    python experiments/bench_fastpath.py
"""

from __future__ import annotations

import time

import numpy as np

from cartpole_mj.blocks.integrator import CommandLimits, Integrator, integrate
from cartpole_mj.blocks.scheme import ControlScheme
from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme
from cartpole_mj.core.coords import ExplicitState


def _best(fn, n: int, repeat: int = 5) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> None:
    n = 20000
    it = Integrator(0.001, CommandLimits(3.0, 30.0))
    vb = np.zeros(1)
    v1 = np.array([1.0])

    def float_integrator(k: int) -> None:
        step = it.step
        for _ in range(k):
            step(1.0)

    def array_integrator(k: int) -> None:
        for _ in range(k):
            integrate(vb, v1, 0.001, 3.0, 30.0)

    config = RunConfig()
    scheme = make_scheme(config, make_plant(config))
    stacked = ControlScheme.stacked([make_scheme(config, make_plant(config))], [config.design.physical.l])
    x = ExplicitState(3.0, 0.1, 0.5, 0.2)
    xa = ExplicitState(*(np.array([c]) for c in x))
    ref = np.zeros(1)

    def float_scheme(k: int) -> None:
        step = scheme.step
        for _ in range(k):
            step(x, 0.0)

    def array_scheme(k: int) -> None:
        step = stacked.step
        for _ in range(k):
            step(xa, ref)

    rows = [("integrator", _best(float_integrator, n), _best(array_integrator, n)),
            ("scheme (selector + laws + integrator)", _best(float_scheme, n), _best(array_scheme, n))]
    print(f"{'block':40} {'float [us]':>11} {'(1,) array [us]':>16} {'ratio':>7}")
    for name, f, a in rows:
        print(f"{name:40} {f:11.3f} {a:16.3f} {a / f:6.1f}x")


if __name__ == "__main__":
    main()
