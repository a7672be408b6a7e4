"""A pytest plugin for ``tests/test_suite_config.py`` (``-p tests.collect_markers``): writes every
collected test's node id and marker names, as they are after the suite's own marking and before
``-m`` deselects, to the JSON file named by ``$CARTPOLE_MJ_TEST_MARKERS`` (one collection answers
both what ``-m quick`` selects and which of the collected tests are ``slow``)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator

import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> Iterator[None]:
    collected = list(items)
    yield
    path = os.environ.get("CARTPOLE_MJ_TEST_MARKERS")
    if path:
        with open(path, "w") as f:
            json.dump({i.nodeid: sorted({m.name for m in i.iter_markers()}) for i in collected}, f)
