"""One BLAS thread while :func:`cartpole_mj.sysid.identify.identify` runs (issue 22 item 2: one core).

The fit's linear algebra is many small problems (the trust-region SVD of a delay-scan Jacobian of
10 000 x 35, the LSMR products, the covariance SVD): OpenBLAS splits each over every core it sees
and its worker threads spin between calls, so on a loaded 2-core machine a 10 000 x 35 SVD took
0.38 s of CPU with the default threads against 0.014 s with one (28 x; 28 000 x 80: 1.70 against
0.32 s; ``experiments/bench_identify.py`` measures the whole fit). numpy and scipy each bundle their
own OpenBLAS (``scipy_openblas64_`` and ``scipy_openblas``); :func:`single_blas_thread` sets both to
one thread through their ``*_set_num_threads`` entry points (found in the loaded libraries, as
``threadpoolctl`` does, without the dependency) and restores them after. Where no OpenBLAS is found
(another BLAS, another OS) it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Iterator

__all__ = ["blas_libraries", "single_blas_thread"]

_SUFFIXES = ("", "64_", "_64_")
_RTLD_NOLOAD = 4
"""``dlopen``'s ``RTLD_NOLOAD`` (Linux): a handle to the copy already loaded, never a new load."""
_PREFIXES = ("openblas", "scipy_openblas")


def blas_libraries() -> list[tuple[ctypes.CDLL, str]]:
    """The OpenBLAS libraries loaded in this process (numpy's and scipy's): ``(library, symbol
    prefix)`` of each whose ``PREFIX_set_num_threads`` / ``PREFIX_get_num_threads`` exist."""
    import numpy  # noqa: F401  (loads numpy's OpenBLAS)
    import scipy.linalg  # noqa: F401  (loads scipy's)

    paths: set[str] = set()
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 6 and "openblas" in parts[-1].lower() and ".so" in parts[-1]:
                    paths.add(parts[-1])
    except OSError:
        return []
    found = []
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path, mode=_RTLD_NOLOAD)  # already loaded: no second copy
        except OSError:
            continue
        for pre in _PREFIXES:
            for suf in _SUFFIXES:
                name = f"{pre}_set_num_threads{suf}"
                if hasattr(lib, name) and hasattr(lib, f"{pre}_get_num_threads{suf}"):
                    found.append((lib, f"{pre}|{suf}"))
                    break
            else:
                continue
            break
    return found


@contextlib.contextmanager
def single_blas_thread(enabled: bool = True) -> Iterator[None]:
    """Run the block with one OpenBLAS thread in every loaded OpenBLAS (module docstring); the
    previous thread counts are restored after. ``enabled=False``: do nothing."""
    if not enabled:
        yield
        return
    saved = []
    for lib, key in blas_libraries():
        pre, suf = key.split("|")
        get = getattr(lib, f"{pre}_get_num_threads{suf}")
        put = getattr(lib, f"{pre}_set_num_threads{suf}")
        get.restype = ctypes.c_int
        put.argtypes = [ctypes.c_int]
        saved.append((put, int(get())))
        put(1)
    try:
        yield
    finally:
        for put, n in saved:
            put(n)
