"""``batch_energies``: the derived columns of a batch (``theta_wrapped``, ``E``, ``Ebar``, ``U``, ``Hd``)
a block of runs at a time, bit for bit :func:`with_energies` of each run, on every scheme, stabiliser
and batch swing-up law with per-run gains, plants and nominal models (held-out: sampled), blocks that
do not divide the batch, non-finite runs (left to the per-run path), and a real batch end to end."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from cartpole_mj.compose import simulate as sim
from cartpole_mj.compose.registry import SWINGUP_LAW_PER_RUN, SWINGUP_LAWS
from cartpole_mj.compose.simulate import (
    DERIVED_COLUMNS,
    batch_energies,
    make_scheme,
    simulate_batch,
    with_energies,
)
from cartpole_mj.simulation.trajectory import RECORDED
from cartpole_mj.sweep.runner import _wrap
from cartpole_mj.sweep.spec import parse_spec, scenario_config


def _setups(data: dict) -> list:
    spec = parse_spec(data, "test.toml")
    return [scenario_config(s.params, s.seed) for s in spec.scenarios()]


def _columns(rng: np.random.Generator, b: int, n: int) -> dict[str, np.ndarray]:
    cols = {"t": np.broadcast_to(np.arange(n) * 0.001, (b, n)).copy()}
    cols["theta"] = rng.normal(0.0, 4.0, (b, n))
    pi = np.pi  # the wrap's edges: multiples of pi, signed zero, large angles
    cols["theta"][:, :10] = [0.0, -0.0, pi, -pi, 2 * pi, -3 * pi, 5 * pi, 1e6, -1e6, np.nextafter(pi, 0)]
    cols["x_c"] = rng.normal(0.0, 0.3, (b, n))
    cols["theta_dot"] = rng.normal(0.0, 5.0, (b, n))
    cols["x_c_dot"] = rng.normal(0.0, 1.0, (b, n))
    cols["x_c_ref"] = rng.choice([0.0, 0.2], (b, 1)) * np.ones((b, n))
    for c in RECORDED:
        cols.setdefault(c, rng.normal(0.0, 1.0, (b, n)))
    return cols


def _reference(cols: dict[str, np.ndarray], configs: list, schemes: list, j: int) -> dict:
    run = {k: np.ascontiguousarray(v[j]) for k, v in cols.items()}
    c = configs[j]
    return with_energies(run, schemes[j], c.design.physical, c.swingup.kc)


def _check(configs: list, block: int, seed: int = 0, n: int = 257) -> int:
    """Compare; returns how many runs the batch path computed (the rest: None, per run)."""
    rng = np.random.default_rng(seed)
    schemes = [make_scheme(c) for c in configs]
    cols = _columns(rng, len(configs), n)
    got = batch_energies(cols, schemes, configs, block=block)
    done = 0
    for j, g in enumerate(got):
        if g is None:
            continue
        done += 1
        ref = _reference(cols, configs, schemes, j)
        assert list(g) == list(DERIVED_COLUMNS)
        for k in DERIVED_COLUMNS:
            assert g[k].shape == ref[k].shape, k
            assert g[k].dtype == ref[k].dtype, k
            assert np.array_equal(g[k].view(np.int64), np.asarray(ref[k]).view(np.int64)), (j, k)
    return done


# the laws other than the thesis's design a basin per plant (seconds each): marked slow (the thesis's
# law with the uncompiled stabilisers covers the numpy block path and the laws that do not stack)
SWINGUP_BATCH = [law if law == "thesis" else pytest.param(law, marks=pytest.mark.slow)
                 for law in sorted(set(SWINGUP_LAWS) - SWINGUP_LAW_PER_RUN)]


@pytest.mark.parametrize("compiled", ["1", "0"])  # the compiled pass and the numpy block path
@pytest.mark.parametrize("law", SWINGUP_BATCH)
@pytest.mark.parametrize("scheme", ["explicit", "implicit"])
def test_every_law_and_stabilizer_bit_for_bit(law: str, scheme: str, compiled: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CARTPOLE_MJ_COMPILED", compiled)
    sample = {"n": 7, "m_p": {"uniform": [0.1, 0.4]}, "kv": {"loguniform": [150.0, 600.0]},
              "Ebar_star": {"uniform": [1.0, 2.5]}, "l": {"uniform": [0.25, 0.4]}}
    if law != "thesis":  # its basin is designed per plant (seconds each): fewer plants
        sample = {"n": 1, "kv": {"loguniform": [150.0, 600.0]}}
    configs = [s.config for s in _setups({
        "sweep": {"seed": 3},
        "base": {"duration": 1.0, "theta_dot0": 3.0, "scheme": scheme, "swingup": law},
        "grid": {"stabilizer": ["pid-pbc", "lqr", "ida-pbc"]},
        "sample": sample,
    })]
    # mixed stabilisers in one block (laws that do not stack: per run), then one stabiliser per block
    assert _check(configs, block=5, seed=1) == len(configs)
    by_stab = sorted(configs, key=lambda c: str(c.stabilizer))
    assert _check(by_stab, block=7, seed=2) == len(by_stab)


def test_nominal_model_and_nonfinite_runs() -> None:
    configs = [s.config for s in _setups({
        "sweep": {"seed": 4},
        "base": {"duration": 1.0, "theta_dot0": 3.0, "design": "nominal"},
        "sample": {"n": 10, "m_p": {"uniform": [0.1, 0.4]}, "kv": {"loguniform": [150.0, 600.0]}},
    })]
    schemes = [make_scheme(c) for c in configs]
    cols = _columns(np.random.default_rng(5), len(configs), 100)
    cols["theta_dot"][6, 40] = np.nan  # run 6's block goes per run; the others' blocks do not
    got = batch_energies(cols, schemes, configs, block=4)
    assert [g is None for g in got] == [j in (4, 5, 6, 7) for j in range(10)]
    for j in (0, 3, 8, 9):
        ref = _reference(cols, configs, schemes, j)
        for k in DERIVED_COLUMNS:
            assert np.array_equal(got[j][k], ref[k]), (j, k)


@pytest.mark.parametrize("wrapped", [False, True])  # the compiled batch; the Python loop (sensing, delay)
def test_simulate_batch_trajectories_as_per_run(monkeypatch: pytest.MonkeyPatch, wrapped: bool) -> None:
    """A real batch: every column and metric as with the energies computed run by run (before)."""
    base = {"duration": 2.0, "theta_dot0": 3.0}
    if wrapped:
        base.update({"noise_theta": 0.002, "delay_ms": 2.0, "velocity_filter_hz": 40.0})
    setups = _setups({
        "sweep": {"seed": 6},
        "base": base,
        "grid": {"stabilizer": ["pid-pbc", "lqr"]},
        "sample": {"n": 9, "m_p": {"uniform": [0.1, 0.4]}, "kv": {"loguniform": [150.0, 600.0]}},
    })
    configs = [s.config for s in setups]
    new = simulate_batch(configs, functools.partial(_wrap, setups))
    monkeypatch.setattr(sim, "batch_energies", lambda cols, schemes, run: [None] * len(run))
    old = simulate_batch(configs, functools.partial(_wrap, setups))
    for a, b in zip(new, old, strict=True):
        assert list(a.trajectory.columns) == list(b.trajectory.columns)
        for k, col in b.trajectory.columns.items():
            assert np.array_equal(a.trajectory[k], col, equal_nan=True), k
        assert a.metrics.keys() == b.metrics.keys()
        assert {k: v for k, v in a.metrics.items() if k != "wall_time_s"} == \
            {k: v for k, v in b.metrics.items() if k != "wall_time_s"}


def test_finite_max_abs_compiled_equals_numpy() -> None:
    """The metrics' peaks (``_batch_max_abs``) in one compiled pass: the numpy definition's values."""
    from cartpole_mj.blocks.compiled_energies import finite_max_abs

    rng = np.random.default_rng(7)
    a = rng.normal(0.0, 3.0, (9, 50))
    a[1, 3], a[2, :] = np.inf, np.nan  # an infinite entry; a row without a finite value
    a[3, ::2], a[4, :] = -np.inf, -0.0
    a[5, 7] = -1e308
    peak, has = finite_max_abs(a)
    mag = np.abs(a)
    ref = np.where(np.isfinite(mag), mag, -np.inf).max(axis=1)
    assert np.array_equal(peak, ref) and np.array_equal(has, np.isfinite(mag).any(axis=1))
    assert not has[2] and peak[4] == 0.0 and peak[5] == 1e308
