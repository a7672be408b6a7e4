"""Identification fits shared between tests: :func:`cartpole_mj.sysid.identify.identify` memoised on
its exact inputs.

A fit is a deterministic function of its recordings, base plant and options
(``tests/sysid/test_identify_defaults.py::test_fit_uses_every_window_start_state_and_is_deterministic``),
so a test that needs the fit another test (or another command of the same test) has already computed
takes that result instead of fitting again. The key is the pickled arguments (every array's bytes, the
base plant's fields, the options): any difference in the inputs is a new fit.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import pickle
from collections.abc import Iterator
from typing import Any

import pytest

import cartpole_mj.sysid.identify as identify_module


def _key(real: Any, args: tuple, kwargs: dict) -> str:
    """The arguments bound to ``identify``'s signature, defaults applied (positional or keyword is the
    same call), without ``progress`` (a bar on stderr changes nothing), hashed."""
    bound = inspect.signature(real).bind(*args, **kwargs)
    bound.apply_defaults()
    items = sorted((n, v) for n, v in bound.arguments.items() if n != "progress")
    return hashlib.sha256(pickle.dumps(items, protocol=5)).hexdigest()


class IdentifyMemo:
    """``identify`` with a memory: :meth:`__call__` fits once per distinct input (``fits`` counts the
    real fits, ``hits`` the calls answered from memory)."""

    def __init__(self) -> None:
        self._done: dict[str, Any] = {}
        self._real = identify_module.identify
        self.fits = self.hits = 0

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        k = _key(self._real, args, kwargs)
        if k in self._done:
            self.hits += 1
        else:
            self.fits += 1
            self._done[k] = self._real(*args, **kwargs)
        return self._done[k]

    @contextlib.contextmanager
    def installed(self) -> Iterator[IdentifyMemo]:
        """Within: ``cartpole_mj.sysid.identify.identify`` (what the CLI calls) is this memo."""
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(identify_module, "identify", self)
            yield self
