"""The test suite's own configuration: the quick subset the README names (``pytest -m quick``) and the
session design cache shared by pytest-xdist workers (tests/conftest.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.runs_commands
def test_the_quick_subset_is_the_pure_layers_and_the_docs_text_without_slow_tests() -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_")}
    proc = subprocess.run([sys.executable, "-m", "pytest", "--co", "-q", "-m", "quick",
                           "-p", "no:cacheprovider", "-p", "no:xdist"], cwd=REPO, capture_output=True,
                          text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    ids = [line for line in proc.stdout.splitlines() if "::" in line]
    dirs = {i.split("::")[0].split("/")[1] for i in ids}
    assert dirs == {"schema", "core", "controllers", "blocks", "design", "test_docs.py"}, dirs
    # every iLQR test file (test_trajopt*.py, present and future) and the MuJoCo-simulating design tests
    slow_design = ("tests/design/test_trajopt", "tests/design/test_reward_cost",
                   "tests/design/test_knot_model", "tests/design/test_feasibility",
                   "tests/core/test_headless")
    assert not [i for i in ids if i.startswith(slow_design)]
    # the documented-number checks run commands: not quick; nor is anything slow or browser
    assert not [i for i in ids if "test_documented_numbers_match_their_command" in i]
    slow = subprocess.run([sys.executable, "-m", "pytest", "--co", "-q", "-m", "slow", "tests/design",
                           "-p", "no:cacheprovider", "-p", "no:xdist"], cwd=REPO, capture_output=True,
                          text=True, timeout=600)
    slow_ids = {line for line in slow.stdout.splitlines() if "::" in line}
    assert not slow_ids & set(ids)
    assert len(ids) > 200


def test_xdist_workers_share_the_session_design_cache() -> None:
    """Every process of one session (controller and workers) uses one fresh design cache, not the user's."""
    cache = os.environ["CARTPOLE_MJ_CACHE"]
    assert cache == os.environ["CARTPOLE_MJ_TEST_SESSION_CACHE"]
    assert Path(cache).is_dir() and "cartpole-mj-test-cache-" in Path(cache).name
