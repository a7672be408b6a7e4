"""Shared fixtures.

Every test runs in its own temporary directory (``_run_in_tmp``), so nothing a test or a library
call writes to the current directory lands in the checkout: MuJoCo appends its warnings (e.g. an
unstable simulation) to ``MUJOCO_LOG.TXT`` in the current directory, and default output paths such
as ``sweeps/<name>`` are relative. Subprocesses started by tests import this checkout's package
through ``PYTHONPATH`` (set below), whatever their working directory. The design cache
(:mod:`cartpole_mj.design.design_cache`) points at a fresh directory per session, shared by the
session's pytest-xdist workers: tests compute their designs and never read or write the user's cache.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
"""The thread variables of :data:`cartpole_mj.sweep.execute.SINGLE_THREAD_ENV` (the sweep's workers)."""


def _one_blas_thread() -> dict[str, str | None] | None:
    """Load numpy's and scipy's OpenBLAS with one thread in this process, then restore the environment.

    ``pytest -n auto`` runs one worker per core, so a BLAS thread pool per library per worker only
    oversubscribes the cores; its threads spin while they wait, and that spinning is CPU time (the
    backlash fit of tests/sysid/test_identify_defaults.py: 6.8 s of CPU with the default 2 + 2
    threads, 3.8 s with 1, identical estimates). The libraries read the variables when they are loaded,
    so they are set only while numpy and scipy.linalg are imported here (a user's own setting is
    kept); subprocesses and the sweep's pools see the environment as it was (tests/sweep/test_execute.py
    checks that the pools set these variables themselves). Returns the variables as they were, or None
    when numpy was already imported (nothing changed)."""
    import sys

    if "numpy" in sys.modules:
        return None
    saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARS}
    for k in BLAS_THREAD_VARS:
        os.environ.setdefault(k, "1")
    try:
        import numpy  # noqa: F401
        import scipy.linalg  # noqa: F401
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return saved


BLAS_ENV_BEFORE = _one_blas_thread()

from cartpole_mj.core.params import Physical  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
if os.environ.get("PYTEST_XDIST_WORKER") and os.environ.get("CARTPOLE_MJ_TEST_SESSION_CACHE"):
    # a pytest-xdist worker: the session's cache, made by the controlling process (which removes it),
    # so a design computed by one worker is read by the other (entries are written atomically)
    os.environ["CARTPOLE_MJ_CACHE"] = os.environ["CARTPOLE_MJ_TEST_SESSION_CACHE"]
else:
    _CACHE = tempfile.mkdtemp(prefix="cartpole-mj-test-cache-")
    os.environ["CARTPOLE_MJ_CACHE"] = os.environ["CARTPOLE_MJ_TEST_SESSION_CACHE"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)


TESTS = Path(__file__).resolve().parent
NUMBA_KERNELS = ("cartpole_mj/blocks/_kernels.py", "cartpole_mj/plant/mujoco_compiled.py",
                 "cartpole_mj/plant/mujoco_batch_compiled.py", "cartpole_mj/plant/snf_kernel.py")
"""The modules with numba kernels cached on disk (``cache=True``: in ``__pycache__`` next to them)."""
_COMPILE = ("from cartpole_mj.blocks.compiled import warm_up; warm_up()\n"
            "import cartpole_mj.plant.mujoco_compiled, cartpole_mj.plant.mujoco_batch_compiled\n"
            "import cartpole_mj.sweep._worker\n"
            "import numpy as np\nfrom cartpole_mj.plant.snf_kernel import snf_batch_period\n"
            "z = np.zeros(1)\nsnf_batch_period(z, z, z, z, z, 1.0, 1.0, 1.0, 1e-3, 1, 0.5, True)\n")
"""Compiles every kernel: the blocks' (:func:`cartpole_mj.blocks.compiled.warm_up`), the MuJoCo
callbacks' (at import), through the sweep's warm-up chunk the engines' calls of them, and the batch
SNF's period (the types :mod:`cartpole_mj.plant.snf` calls it with)."""


_COMPILING: list = []
"""The compiling child of :func:`_compile_kernels_once` (reaped in ``pytest_unconfigure``)."""


def pytest_unconfigure(config: pytest.Config) -> None:
    for proc in _COMPILING:
        proc.wait()


def _numba_cache_cold(root: Path = REPO) -> bool:
    """Whether a kernel module has no numba cache index newer than its source (a fresh clone, an
    edited kernel): then every process that needs the kernels compiles them (seconds of CPU each).
    A ``NUMBA_CACHE_DIR`` elsewhere is not looked into (False)."""
    if os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("NUMBA_DISABLE_JIT"):
        return False
    for rel in NUMBA_KERNELS:
        src = root / rel
        try:
            mtime = src.stat().st_mtime
        except OSError:
            return False
        index = list((src.parent / "__pycache__").glob(f"{src.stem}.*.nbi"))
        if not index or min(p.stat().st_mtime for p in index) < mtime:
            return True
    return False


def _compile_kernels_once(config: pytest.Config) -> None:
    """On pytest-xdist's controller with a cold numba cache (:func:`_numba_cache_cold`), compile the
    kernels once in a child process before the workers need them, instead of in each worker.

    The child holds an exclusive ``flock`` on a lock file taken here, before any worker starts (the
    workers are started after ``pytest_configure``); each worker takes a shared lock on it when its
    conftest is imported, before it imports a test module, so it waits for the compilation and then
    loads the kernels from the cache. Without xdist, with a warm cache, or if anything fails here,
    nothing changes (each process compiles what it needs, as before)."""
    import fcntl
    import subprocess
    import sys

    if os.environ.get("PYTEST_XDIST_WORKER") or not getattr(config.option, "numprocesses", None) \
            or not _numba_cache_cold():
        return
    lock = Path(os.environ["CARTPOLE_MJ_TEST_SESSION_CACHE"]) / "numba-compile.lock"
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # held by the child's copy of the descriptor until it exits
        _COMPILING.append(subprocess.Popen([sys.executable, "-c", _COMPILE], cwd=REPO, pass_fds=(fd,),
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         env={**os.environ, **dict.fromkeys(BLAS_THREAD_VARS, "1")}))
        os.environ["CARTPOLE_MJ_TEST_NUMBA_LOCK"] = str(lock)  # inherited by the workers
    except OSError:
        return
    finally:
        os.close(fd)


def _wait_for_compiled_kernels() -> None:
    """In a pytest-xdist worker: wait until the controller's compilation (:func:`_compile_kernels_once`)
    is done (a shared lock on its lock file)."""
    import fcntl

    path = os.environ.get("CARTPOLE_MJ_TEST_NUMBA_LOCK")
    if not path or not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)
    finally:
        os.close(fd)


_wait_for_compiled_kernels()
QUICK = ("schema", "core", "controllers", "blocks", "design", "test_docs.py")
"""The quick subset (``pytest -m quick``, named in the README): the tests of the pure layers and of the
documentation text, seconds in all. A test there that is ``slow`` or ``browser`` stays out of it."""
QUICK_EXCLUDE = ("design/test_trajopt", "design/test_reward_cost", "design/test_knot_model",
                 "design/test_feasibility", "design/test_plan_family", "blocks/test_compiled",
                 "core/test_headless",
                 "controllers/test_energy_pumping.py::test_the_implicit_scheme_runs_the_implicit_law")
"""Test files under :data:`QUICK` left out of it (prefixes of paths or of node ids): the optimal-control
designs (iLQR; the plan family was a third of the quick subset's CPU time), the design tests that
simulate the MuJoCo plant, the numba-compiled kernels (compiled on a fresh clone: 11 s of CPU for
that file alone), the headless-GL tests (fresh interpreters loading dm_control) and a scheme built
whole (its basin selector estimates the preset basin: thousands of simulated periods), seconds
per test. They stay in the default suite."""


LONGEST_FIRST: tuple[str, ...] = (
    "sysid/test_identify_defaults.py", "sysid/test_identify_pi.py", "test_entry_points.py",
    "rig/test_stop_signals.py", "sysid/test_identify_judged.py", "calibrate/test_workflow.py",
    "sweep/test_dask.py", "compose/test_drive.py", "sysid/test_recording.py", "compose/test_robust.py",
    "envs/test_policy.py", "sweep/test_claim.py", "sysid/test_identify_length.py", "test_suite_config.py",
    "viz/test_web.py", "cli/test_numeric_bounds.py", "rig/test_faults.py", "core/test_headless.py",
    "design/test_plan_family.py", "envs/test_gym_env.py", "sweep/test_pool.py", "sweep/test_sweep.py",
    "sweep/test_studies.py", "analysis/test_basin.py",
)
"""Test files (paths under ``tests/``) that take the longest in the default suite, longest first (a
file's setup, tests and teardown together, in CPU time, printed by ``experiments/bench_suite.py``):
:func:`_longest_first` starts them first."""


def _quick(parts: tuple[str, ...]) -> bool:
    return bool(parts) and parts[0] in QUICK and not "/".join(parts).startswith(QUICK_EXCLUDE)


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """With ``-m quick`` alone, do not even import the other test modules (collecting the whole suite
    imports MuJoCo, dm_control, rerun and Dask: most of the quick subset's time)."""
    if (config.getoption("markexpr", "") or "").strip() != "quick":
        return None
    try:
        parts = collection_path.resolve().relative_to(TESTS).parts
    except ValueError:
        return None
    if not parts or parts[-1] in {"conftest.py", "__init__.py"} or _quick(parts) \
            or (len(parts) == 1 and parts[0] in QUICK):
        return None
    return True


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the quick subset (:data:`QUICK`): every test under those directories or files, except
    :data:`QUICK_EXCLUDE`, ``slow`` and ``browser`` tests and the documented-number checks that run
    commands (``runs_commands``)."""
    for item in items:
        try:
            parts = Path(item.path).resolve().relative_to(TESTS).parts
        except ValueError:
            continue
        if not _quick(parts) or item.get_closest_marker("slow") or item.get_closest_marker("browser"):
            continue
        if _nodeid_under_tests(item).startswith(QUICK_EXCLUDE):  # a test of a quick file
            continue
        if item.get_closest_marker("runs_commands"):
            continue
        item.add_marker(pytest.mark.quick)
    _longest_first(items)


def _nodeid_under_tests(item: pytest.Item) -> str:
    """The item's node id relative to ``tests/`` (``controllers/test_x.py::test_y[p]``)."""
    head, sep, tail = item.nodeid.partition("::")
    return Path(head).as_posix().removeprefix("tests/") + sep + tail


def _longest_first(items: list[pytest.Item]) -> None:
    """Put the files of :data:`LONGEST_FIRST` first, in its order (a stable sort: the tests of a
    file and the other files keep their order). With ``--dist loadfile`` a worker takes the next file
    when it is nearly done, so the long files start at once and the short ones fill the end."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    order = {}
    for item in items:
        try:
            rel = Path(item.path).resolve().relative_to(TESTS).as_posix()
        except ValueError:
            rel = ""
        order[item.nodeid] = rank.get(rel, len(rank))
    items.sort(key=lambda item: order[item.nodeid])


def pytest_configure(config: pytest.Config) -> None:
    """Two settings for the suite's speed (the wall time of ``pytest -n auto --dist loadfile``), and
    the numba kernels compiled once for all workers on a cold cache (:func:`_compile_kernels_once`).

    - pytest rewrites the asserts of every module of a package that ships a pytest plugin, so
      importing hypothesis (a plugin's package) cost ~1 s of CPU per process when the rewritten files
      are not cached (a fresh clone, ``PYTHONDONTWRITEBYTECODE``); its own asserts need no
      introspection, so it is imported as it is. The suite's test modules are still rewritten.
    - pytest-xdist hands files to the workers in the order of :func:`pytest_collection_modifyitems`
      (:data:`LONGEST_FIRST`), not re-sorted by their number of tests (``--loadscope-reorder``, which
      ran a long file with few tests last, alone on one worker)."""
    _compile_kernels_once(config)
    must_rewrite = getattr(getattr(config.pluginmanager, "rewrite_hook", None), "_must_rewrite", None)
    if isinstance(must_rewrite, set):
        must_rewrite.difference_update(_LIBRARIES_NOT_REWRITTEN)
    if getattr(config.option, "loadscopereorder", None):
        config.option.loadscopereorder = False


_LIBRARIES_NOT_REWRITTEN = ("hypothesis", "platformdirs")


@pytest.fixture(autouse=True)
def _run_in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run the test with its ``tmp_path`` as the current directory."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def blas_env_before() -> dict[str, str | None] | None:
    """The BLAS thread variables as the suite was started with them (:func:`_one_blas_thread`), None
    when numpy was imported before the conftest (the libraries kept their default)."""
    return BLAS_ENV_BEFORE


@pytest.fixture(params=[0.0, 0.0276], ids=["r1=0", "r1=0.0276"])
def physical(request: pytest.FixtureRequest) -> Physical:
    """The thesis pendulum without and with joint friction."""
    return Physical(r1=request.param)
