"""One BLAS thread while :func:`cartpole_mj.sysid.identify.identify` runs (issue 22 item 2: one core).

The fit's linear algebra is many small problems (the trust-region SVD of a delay-scan Jacobian of
10 000 x 35, the LSMR products, the covariance SVD): OpenBLAS splits each over every core it sees
and its worker threads spin between calls, so on a loaded 2-core machine a 10 000 x 35 SVD took
0.38 s of CPU with the default threads against 0.014 s with one (28 x; 28 000 x 80: 1.70 against
0.32 s; ``experiments/bench_identify.py`` measures the whole fit). numpy and scipy each bundle their
own OpenBLAS; :func:`single_blas_thread` limits every BLAS loaded in the process to one thread with
:func:`threadpoolctl.threadpool_limits` and restores the previous counts after. Where no BLAS that
``threadpoolctl`` knows is loaded it does nothing.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

__all__ = ["blas_thread_counts", "single_blas_thread"]


def blas_thread_counts() -> list[int]:
    """The thread count of every BLAS loaded in this process (numpy's and scipy's OpenBLAS: one entry
    each), as :func:`threadpoolctl.threadpool_info` reports them."""
    import numpy  # noqa: F401  (loads numpy's BLAS)
    import scipy.linalg  # noqa: F401  (loads scipy's)
    from threadpoolctl import threadpool_info

    return [int(info["num_threads"]) for info in threadpool_info() if info.get("user_api") == "blas"]


@contextlib.contextmanager
def single_blas_thread(enabled: bool = True) -> Iterator[None]:
    """Run the block with one thread in every loaded BLAS (module docstring); the previous thread
    counts are restored after. ``enabled=False``: do nothing."""
    if not enabled:
        yield
        return
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
