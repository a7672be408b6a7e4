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


# --- entries prove what they are (issue 21, item 4) -------------------------------------------------


def _one_warning(record: list[warnings.WarningMessage], path: Path) -> str:
    """The one cache warning of a lookup; it names ``path``."""
    cache_warnings = [str(w.message) for w in record if "design cache entry" in str(w.message)]
    assert len(cache_warnings) == 1, cache_warnings
    assert str(path) in cache_warnings[0]
    return cache_warnings[0]


def _entry_of(cache: Path, name: str, before: set[Path]) -> Path:
    (entry,) = set(cache.glob(f"{name}-*.npz")) - before
    return entry


def test_swapped_entries_are_recomputed_with_a_warning_naming_the_file(cache: Path):
    design, calls = _counted()
    design(1.0)
    one = _entry_of(cache, "toy", set())
    design(2.0)
    two = _entry_of(cache, "toy", {one})
    a, b = one.read_bytes(), two.read_bytes()
    one.write_bytes(b)  # each file now holds the other design, headers and digests intact
    two.write_bytes(a)
    for x, entry in ((1.0, one), (2.0, two)):
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            r, s = design(x)
        assert "holds another design" in _one_warning(got, entry)
        assert r[0] == x and s == x / 7  # the fresh computation, not the swapped one
    assert calls == [1.0, 2.0, 1.0, 2.0]
    design(1.0), design(2.0)  # the entries were replaced by the right ones
    assert calls == [1.0, 2.0, 1.0, 2.0]


def test_a_swapped_basin_entry_is_not_used_for_another_stabiliser(cache: Path,
                                                                   monkeypatch: pytest.MonkeyPatch):
    """The issue's case: the PID-PBC basin copied over the LQR entry was used silently."""
    from cartpole_mj.compose import robust
    from cartpole_mj.compose.registry import DesignSpec

    plant = PlantParams()
    spec = DesignSpec(plant.nominal())
    preset = robust.RobustPreset(samples=8, duration=1.0)
    basin = robust.preset_basin.__wrapped__  # the disk-cached function under the per-process cache

    def estimate(stabilizer: str):
        return basin(stabilizer, spec.physical, tuple(spec.Q), float(spec.R), plant.velocity_limit,
                     plant.acceleration_limit, preset)

    lqr = estimate("lqr")
    lqr_entry = _entry_of(cache, "basin", set())
    pid = estimate("pid-pbc")
    pid_entry = _entry_of(cache, "basin", {lqr_entry})
    assert lqr.to_dict() != pid.to_dict()
    lqr_entry.write_bytes(pid_entry.read_bytes())
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        again = estimate("lqr")
    assert "pid-pbc" in _one_warning(got, lqr_entry)  # the warning says what the entry held
    monkeypatch.setenv("CARTPOLE_MJ_CACHE", "off")
    assert again.to_dict() == lqr.to_dict() == estimate("lqr").to_dict()  # equal to a fresh computation


def test_an_entry_whose_content_was_edited_is_recomputed(cache: Path):
    design, calls = _counted()
    design(3.0)
    entry = _entry_of(cache, "toy", set())
    with np.load(entry, allow_pickle=False) as f:
        header = str(f["__header__"])
    np.savez(entry, __header__=np.array(header), a=np.array([9.0, 1.0, np.nan, 1 / 3]))  # key intact
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        r, _ = design(3.0)
    assert "digest" in _one_warning(got, entry)
    assert r[0] == 3.0 and calls == [3.0, 3.0]


def test_an_entry_without_key_material_is_recomputed(cache: Path):
    """An entry from before the check (or any foreign npz) cannot prove what it is."""
    design, calls = _counted()
    design(4.0)
    entry = _entry_of(cache, "toy", set())
    np.savez(entry, __header__=np.array('{"result": {"s": 99.0}, "warnings": []}'),
             a=np.array([9.0]))
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        r, s = design(4.0)
    _one_warning(got, entry)
    assert r[0] == 4.0 and s == 4.0 / 7 and calls == [4.0, 4.0]


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.99])
def test_a_truncated_entry_is_recomputed(cache: Path, keep: float):
    design, calls = _counted()
    design(5.0)
    entry = _entry_of(cache, "toy", set())
    data = entry.read_bytes()
    entry.write_bytes(data[: int(len(data) * keep)])
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        r, _ = design(5.0)
    _one_warning(got, entry)
    assert r[0] == 5.0 and calls == [5.0, 5.0]
    assert entry.read_bytes() == data  # replaced by the good entry


def _path_of_entry(cache: Path, design, x: float) -> tuple[Path, bytes]:
    """Compute ``design(x)`` once, return its entry's path and bytes, and remove the entry."""
    design(x)
    entry = _entry_of(cache, "toy", set())
    data = entry.read_bytes()
    entry.unlink()
    return entry, data


def test_a_fifo_at_an_entry_path_does_not_hang_the_lookup(cache: Path):
    import os
    import threading

    design, calls = _counted()
    entry, data = _path_of_entry(cache, design, 6.0)
    os.mkfifo(entry)
    out: list = []

    def lookup() -> None:
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            out.append((design(6.0), got))

    worker = threading.Thread(target=lookup, daemon=True)
    worker.start()
    worker.join(timeout=20.0)
    if worker.is_alive():  # blocked in open(): release it (a writer opens the FIFO) before failing
        os.close(os.open(entry, os.O_WRONLY | os.O_NONBLOCK))
        worker.join(timeout=5.0)
        pytest.fail("the lookup blocked on a FIFO at the entry's path")
    ((r, _), got), = out
    assert "FIFO" in _one_warning(got, entry)
    assert r[0] == 6.0 and calls == [6.0, 6.0]
    assert entry.is_file() and not entry.is_symlink() and entry.read_bytes() == data  # replaced


@pytest.mark.parametrize("target", ["/dev/zero", "/dev/null", "entry", "missing"])
def test_a_symlink_at_an_entry_path_is_not_followed(cache: Path, target: str):
    import os

    design, calls = _counted()
    entry, data = _path_of_entry(cache, design, 7.0)
    if target == "entry":  # even a link to a good copy of the entry: entries are regular files
        good = cache / "elsewhere.npz"
        good.write_bytes(data)
        target = str(good)
    elif target == "missing":
        target = str(cache / "nothing-here")
    os.symlink(target, entry)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        r, _ = design(7.0)
    assert "symlink" in _one_warning(got, entry)
    assert r[0] == 7.0 and calls == [7.0, 7.0]
    assert not entry.is_symlink() and entry.read_bytes() == data  # the link replaced, its target untouched


def test_a_directory_at_an_entry_path_is_ignored_with_one_warning(cache: Path):
    design, calls = _counted()
    entry, _ = _path_of_entry(cache, design, 8.0)
    entry.mkdir()
    (entry / "inside").write_text("x")
    for n in (2, 3):
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always")
            r, _ = design(8.0)
        assert "directory" in _one_warning(got, entry)  # one warning: no second one from the write
        assert not any("not written" in str(w.message) for w in got)
        assert r[0] == 8.0 and len(calls) == n
    assert entry.is_dir() and (entry / "inside").read_text() == "x"  # left alone


def test_an_entry_whose_stored_warnings_were_edited_is_recomputed(cache: Path):
    import json

    design, calls = _counted()
    with pytest.warns(RuntimeWarning, match="negative start"):
        design(-2.0)
    entry = _entry_of(cache, "toy", set())
    with np.load(entry, allow_pickle=False) as f:
        header = json.loads(str(f["__header__"]))
        arrays = {k: f[k] for k in f.files if k != "__header__"}
    header["warnings"] = []  # silence the design's warning, key and result intact
    np.savez(entry, __header__=np.array(json.dumps(header)), **arrays)
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        design(-2.0)
    assert "digest" in _one_warning(got, entry)
    assert any(str(w.message) == "negative start" for w in got) and calls == [-2.0, -2.0]


def test_concurrent_lookups_compute_a_design_once_under_a_lock(cache: Path):
    """A lookup that finds no entry computes under an exclusive lock on the entry's lock file; another
    lookup of the same design (a thread here; another process takes the same ``flock``) waits for it
    and reads the entry."""
    import fcntl
    import os
    import threading

    calls: list[float] = []
    held: list[bool] = []
    other_started = threading.Event()

    @design_cache.disk_cached("toy", lambda r: ({"a": r}, {}), lambda arrays, _: arrays["a"])
    def design(x: float):
        calls.append(x)
        (lock,) = (cache / ".locks").glob("toy-*.lock")
        fd = os.open(lock, os.O_RDWR)
        try:  # held while the design is computed: a second lock cannot be taken
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            held.append(True)
        else:
            held.append(False)
        finally:
            os.close(fd)
        if len(calls) == 1:
            other = threading.Thread(target=lambda: (other_started.set(), out.append(design(7.0))))
            threads.append(other)
            other.start()
            other_started.wait(timeout=10.0)
        return np.array([x, 2 * x])

    out: list = []
    threads: list[threading.Thread] = []
    first = design(7.0)
    for t in threads:
        t.join(timeout=30.0)
    assert calls == [7.0] and held == [True]  # the other lookup waited and read the entry
    assert len(out) == 1 and np.array_equal(out[0], first)
    assert list(cache.glob("toy-*.npz")) and not list(cache.glob(".toy-*"))
    assert not (cache / ".locks").exists()  # the lock file is removed once the design is done
