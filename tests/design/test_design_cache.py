"""The on-disk design cache: a hit is bit for bit the computation, keys follow the arguments, bad
entries and unwritable directories never fail a design."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.design import design_cache, trajopt


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "cache"
    monkeypatch.setenv("CARTPOLE_MJ_CACHE", str(root))
    return root


def _counted():
    calls = []

    def to_arrays(r):
        return {"a": r[0]}, {"s": r[1]}

    def from_arrays(arrays, header):
        return arrays["a"], header["s"]

    @design_cache.disk_cached("toy", to_arrays, from_arrays)
    def design(x: float, scale: float = 1.0):
        calls.append(x)
        if x < 0:
            warnings.warn("negative start", RuntimeWarning, stacklevel=2)
        return np.array([x, scale, np.nan, 1 / 3]) * scale, float(x) / 7

    return design, calls


def test_a_hit_returns_the_stored_result_and_the_arguments_are_the_key(cache: Path):
    design, calls = _counted()
    a, s = design(1.5)
    b, t = design(1.5)
    assert calls == [1.5]
    assert np.array_equal(a, b, equal_nan=True) and a.dtype == b.dtype and s == t
    design(1.5, scale=2.0)
    design(1.5000000000000002)  # a different float: a different entry
    assert calls == [1.5, 1.5, 1.5000000000000002]
    assert len(list(cache.glob("toy-*.npz"))) == 3
    assert not list(cache.glob(".toy-*"))  # no temporary file left


def test_warnings_of_the_design_are_raised_again_on_a_hit(cache: Path):
    design, calls = _counted()
    with pytest.warns(RuntimeWarning, match="negative start"):
        design(-1.0)
    with pytest.warns(RuntimeWarning, match="negative start"):
        design(-1.0)
    assert calls == [-1.0]


def test_a_corrupt_entry_is_recomputed_with_a_warning(cache: Path):
    design, calls = _counted()
    design(2.0)
    (entry,) = cache.glob("toy-*.npz")
    entry.write_bytes(b"not a zip file")
    with pytest.warns(RuntimeWarning, match="unreadable"):
        a, _ = design(2.0)
    assert calls == [2.0, 2.0] and a[0] == 2.0
    design(2.0)  # replaced by a good entry
    assert calls == [2.0, 2.0]


@pytest.mark.parametrize("value", ["off", "0", ""])
def test_the_cache_can_be_disabled(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, value: str):
    monkeypatch.setenv("CARTPOLE_MJ_CACHE", value)
    assert design_cache.cache_dir() is None
    design, calls = _counted()
    design(1.0)
    design(1.0)
    assert calls == [1.0, 1.0]
    assert not list(Path(tmp_path).rglob("*.npz"))


def test_default_location_follows_xdg(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    monkeypatch.delenv("CARTPOLE_MJ_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert design_cache.cache_dir() == tmp_path / "cartpole-mj"


def test_an_unwritable_cache_path_only_warns(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the directory should be")
    monkeypatch.setenv("CARTPOLE_MJ_CACHE", str(blocker / "cache"))
    design, _ = _counted()
    with pytest.warns(RuntimeWarning, match="not written"):
        a, _ = design(3.0)
    assert a[0] == 3.0


def test_a_cached_swingup_plan_is_bit_for_bit_the_computed_one(cache: Path, monkeypatch: pytest.MonkeyPatch):
    refined = []
    refine = trajopt._refine
    monkeypatch.setattr(trajopt, "_refine", lambda *a: refined.append(1) or refine(*a))
    plant = PlantParams()
    from cartpole_mj.compose.registry import DesignSpec

    P = tuple(tuple(float(c) for c in row) for row in DesignSpec(plant.nominal()).lqr().P)
    args = (("project", plant, 0.001), (0.4, 0.0, 0.0, 0.0), 0.1, 0.01, plant.acceleration_limit,
            plant.velocity_limit, 0.9, P, 15.5)
    compute = trajopt.design_swingup.__wrapped__  # the disk-cached function under the per-process cache
    first = compute(*args, max_iter=3)
    assert len(list(cache.glob("swingup-plan-*.npz"))) == 1
    second = compute(*args, max_iter=3)
    assert len(refined) == 1  # the second plan came from the disk
    for name in ("z", "v", "K", "K_hold"):
        a, b = getattr(first, name), getattr(second, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    for name in ("control_period", "t_basin", "feasible", "peak", "cost", "x_ref"):
        a, b = getattr(first, name), getattr(second, name)
        assert a == b or (a != a and b != b), name
    compute(*args, max_iter=4)  # another argument: another entry
    assert len(list(cache.glob("swingup-plan-*.npz"))) == 2


def test_warnings_are_passed_on_once_and_also_when_the_design_raises(cache: Path):
    def to_arrays(r):
        return {}, {"r": r}

    @design_cache.disk_cached("noisy", to_arrays, lambda _, h: h["r"])
    def design(x: float) -> float:
        for _ in range(3):
            warnings.warn("repeated", RuntimeWarning, stacklevel=2)
        warnings.warn("a user warning", UserWarning, stacklevel=2)
        if x < 0:
            raise ValueError("bad start")
        return x

    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        assert design(1.0) == 1.0
    assert [(w.category, str(w.message)) for w in got] == [(RuntimeWarning, "repeated"),
                                                           (UserWarning, "a user warning")]
    with warnings.catch_warnings(record=True) as hit:
        warnings.simplefilter("always")
        assert design(1.0) == 1.0  # from the disk: the same warnings, same categories
    assert [(w.category, str(w.message)) for w in hit] == [(w.category, str(w.message)) for w in got]
    with warnings.catch_warnings(record=True) as failed:
        warnings.simplefilter("always")
        with pytest.raises(ValueError, match="bad start"):
            design(-1.0)
    assert {str(w.message) for w in failed} == {"repeated", "a user warning"}
    assert len(list(cache.glob("noisy-*.npz"))) == 1  # nothing stored for the failed design
