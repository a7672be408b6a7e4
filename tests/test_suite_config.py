"""The test suite's own configuration: the quick subset the README names (``pytest -m quick``) and the
session design cache shared by pytest-xdist workers (tests/conftest.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.runs_commands
def test_the_quick_subset_is_the_pure_layers_and_the_docs_text_without_slow_tests(tmp_path: Path) -> None:
    markers = tmp_path / "markers.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    env["CARTPOLE_MJ_TEST_MARKERS"] = str(markers)
    proc = subprocess.run([sys.executable, "-m", "pytest", "--co", "-q", "-m", "quick",
                           "-p", "no:cacheprovider", "-p", "no:xdist", "-p", "tests.collect_markers"],
                          cwd=REPO, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    ids = [line for line in proc.stdout.splitlines() if "::" in line]
    dirs = {i.split("::")[0].split("/")[1] for i in ids}
    assert dirs == {"schema", "core", "controllers", "blocks", "design", "test_docs.py"}, dirs
    # every iLQR test file (test_trajopt*.py, present and future) and the MuJoCo-simulating design tests
    slow_design = ("tests/design/test_trajopt", "tests/design/test_reward_cost",
                   "tests/design/test_knot_model", "tests/design/test_feasibility",
                   "tests/design/test_plan_family", "tests/blocks/test_compiled", "tests/core/test_headless")
    assert not [i for i in ids if i.startswith(slow_design)]
    # a test of a quick file left out by its node id (it builds a whole scheme: the preset basin)
    assert not [i for i in ids if "test_the_implicit_scheme_runs_the_implicit_law" in i]
    assert [i for i in ids if i.startswith("tests/controllers/test_energy_pumping.py::")]
    # the documented-number checks run commands: not quick; nor is anything slow or browser
    assert not [i for i in ids if "test_documented_numbers_match_their_command" in i]
    # the same collection before ``-m`` deselected: what it printed is what it marked quick, and no
    # collected test marked slow is among them (the slow files of tests/design are not even collected)
    marked = json.loads(markers.read_text())
    assert sorted(i for i, names in marked.items() if "quick" in names) == sorted(ids)
    slow_ids = {i for i, names in marked.items() if "slow" in names}
    assert not slow_ids & set(ids)
    assert len(ids) > 200


def test_the_longest_files_are_collected_first_in_their_order(pytestconfig: pytest.Config,
                                                              request: pytest.FixtureRequest) -> None:
    """tests/conftest.py orders the collection by LONGEST_FIRST (pytest-xdist then starts the long files
    first); every name there is a test file (a renamed file would silently lose its place)."""
    # the loaded conftest (importing it again would run its module code a second time)
    conftest = next(p for p in pytestconfig.pluginmanager.get_plugins() if hasattr(p, "LONGEST_FIRST"))
    LONGEST_FIRST = conftest.LONGEST_FIRST
    missing = [name for name in LONGEST_FIRST if not (REPO / "tests" / name).is_file()]
    assert not missing, missing
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    # this session's collection: the listed files first, in the list's order, then the others
    files = list(dict.fromkeys(item.nodeid.split("::")[0].removeprefix("tests/")
                               for item in request.session.items))
    ranked = [f for f in files if f in LONGEST_FIRST]
    assert files[:len(ranked)] == ranked == [f for f in LONGEST_FIRST if f in ranked]
    assert not pytestconfig.getoption("loadscopereorder", False)  # xdist keeps that order


def test_xdist_workers_share_the_session_design_cache() -> None:
    """Every process of one session (controller and workers) uses one fresh design cache, not the user's."""
    cache = os.environ["CARTPOLE_MJ_CACHE"]
    assert cache == os.environ["CARTPOLE_MJ_TEST_SESSION_CACHE"]
    assert Path(cache).is_dir() and "cartpole-mj-test-cache-" in Path(cache).name


def test_a_cold_numba_cache_is_seen_from_the_kernel_modules_and_their_index(
        pytestconfig: pytest.Config, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """tests/conftest.py compiles the numba kernels once on pytest-xdist's controller when their disk
    cache is cold (a fresh clone, an edited kernel), so the workers load them instead of each compiling
    them: cold = a kernel module without a cache index (``__pycache__/<module>.*.nbi``) newer than it."""
    conftest = next(p for p in pytestconfig.pluginmanager.get_plugins() if hasattr(p, "NUMBA_KERNELS"))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)
    root = tmp_path / "clone"
    sources = [root / rel for rel in conftest.NUMBA_KERNELS]
    for src in sources:
        src.parent.mkdir(parents=True, exist_ok=True)
        src.write_text("# kernels\n")
        os.utime(src, (1000.0, 1000.0))
    assert conftest._numba_cache_cold(root)  # a fresh clone: no index
    for src in sources:
        (src.parent / "__pycache__").mkdir(exist_ok=True)
        index = src.parent / "__pycache__" / f"{src.stem}.kernel-12.py311.nbi"
        index.write_bytes(b"")
        os.utime(index, (2000.0, 2000.0))
    assert not conftest._numba_cache_cold(root)  # every module compiled after its last edit
    os.utime(sources[1], (3000.0, 3000.0))
    assert conftest._numba_cache_cold(root)  # one kernel edited since
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not conftest._numba_cache_cold(root)  # a cache elsewhere is not looked into


def test_the_xdist_workers_wait_for_the_controllers_compilation(pytestconfig: pytest.Config, tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A worker's wait (``_wait_for_compiled_kernels``) blocks while the compiling child holds the lock
    and returns once it is released."""
    import fcntl
    import threading

    conftest = next(p for p in pytestconfig.pluginmanager.get_plugins() if hasattr(p, "NUMBA_KERNELS"))
    lock = tmp_path / "numba-compile.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)  # the compiling child
    monkeypatch.setenv("CARTPOLE_MJ_TEST_NUMBA_LOCK", str(lock))
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw9")
    waiter = threading.Thread(target=conftest._wait_for_compiled_kernels, daemon=True)
    waiter.start()
    waiter.join(0.2)
    blocked = waiter.is_alive()
    os.close(fd)  # the child exits
    waiter.join(60.0)  # a liveness bound
    assert blocked and not waiter.is_alive()
