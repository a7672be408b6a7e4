"""The compiled batch's row buffer (``plant.mujoco_batch_compiled._rows_buffer``): a writable float64
array of the shape asked, whose per-run views outlive the array, in memory without transparent huge
pages (their first touch is what cost the batch 0.1-0.2x of the floor on this project's VM)."""

from __future__ import annotations

import gc
import sys
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.plant.mujoco_batch_compiled import _rows_buffer


def test_small_buffers_are_plain_arrays() -> None:
    a = _rows_buffer((11, 4, 10))
    assert a.shape == (11, 4, 10) and a.dtype == np.float64 and a.flags.writeable


def test_a_large_buffer_is_writable_and_its_views_outlive_it() -> None:
    a = _rows_buffer((11, 64, 1001))  # 5.6 MB
    assert a.shape == (11, 64, 1001) and a.dtype == np.float64 and a.flags.c_contiguous
    a[...] = 1.5
    col = a[3, 7]
    del a
    gc.collect()
    col[0] = 2.0  # the mapping lives while a view does
    assert col[0] == 2.0 and (col[1:] == 1.5).all()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/smaps")
def test_a_large_buffer_has_no_huge_pages() -> None:
    """Its mapping is advised MADV_NOHUGEPAGE (numpy's own arrays of this size are MADV_HUGEPAGE,
    VmFlags ``hg``: the kernel then tries to compact memory for 2-MB pages at each first touch)."""
    a = _rows_buffer((11, 512, 1001))  # 45 MB, touched
    a.reshape(-1)[::512] = 0.0
    start = a.ctypes.data
    smaps = Path("/proc/self/smaps").read_text().split("\n")
    for i, line in enumerate(smaps):
        head = line.split(" ", 1)[0]
        if "-" in head and all(c in "0123456789abcdef-" for c in head):
            lo, hi = (int(x, 16) for x in head.split("-"))
            if lo <= start < hi:
                block = smaps[i + 1:i + 40]
                flags = next(x for x in block if x.startswith("VmFlags:")).split()[1:]
                assert "nh" in flags and "hg" not in flags, flags  # MADV_NOHUGEPAGE, not HUGEPAGE
                huge = next(x for x in block if x.startswith("AnonHugePages:"))
                assert huge.split()[1] == "0", huge
                return
    pytest.fail("the buffer's mapping is not in /proc/self/smaps")
