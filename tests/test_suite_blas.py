"""The suite's processes load OpenBLAS with one thread (``tests/conftest.py``, ``_one_blas_thread``)
and leave the environment as it was."""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import pytest

_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
            "openblas_get_num_threads64_", "openblas_get_num_threads")


def _loaded_openblas() -> dict[str, int]:
    """The thread count of every OpenBLAS library mapped into this process (Linux ``/proc``)."""
    maps = Path("/proc/self/maps")
    if not maps.exists():
        pytest.skip("no /proc/self/maps")
    paths = sorted({line.split()[-1] for line in maps.read_text().splitlines()
                    if line.split()[-1].startswith("/") and "openblas" in line.rsplit("/", 1)[-1].lower()})
    out = {}
    for path in paths:
        lib = ctypes.CDLL(path)  # already loaded: the same handle
        for name in _GETTERS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.restype = ctypes.c_int
                out[path] = int(fn())
                break
    return out


def test_numpy_and_scipy_run_openblas_with_one_thread(blas_env_before) -> None:
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401

    if blas_env_before is None:
        pytest.skip("numpy was imported before tests/conftest.py: the libraries kept their default")
    if blas_env_before["OPENBLAS_NUM_THREADS"] not in (None, "1"):
        pytest.skip("OPENBLAS_NUM_THREADS set by the user: kept")
    threads = _loaded_openblas()
    if not threads:
        pytest.skip("no OpenBLAS library found (another BLAS)")
    assert all(n == 1 for n in threads.values()), threads


def test_the_thread_variables_are_not_left_in_the_environment(blas_env_before) -> None:
    """Only the libraries loaded while the conftest ran see them: subprocesses and the sweep's pools
    get the environment the suite was started with (the pools set their own, tests/sweep/test_execute.py)."""
    if blas_env_before is None:
        pytest.skip("numpy was imported before tests/conftest.py: nothing was set")
    assert {k: os.environ.get(k) for k in blas_env_before} == blas_env_before
