"""Fixtures of the rig tests."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests import warm


@pytest.fixture
def emulator():
    proc = warm.Popen([sys.executable, "-m", "cartpole_mj.cli", "emulate", "--port", "0", "--lockstep",
                             "--once", "--idle-timeout", "0.3"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("listening on 127.0.0.1:"), line + proc.stderr.read()
    port = int(line.split(":")[1].split()[0])
    yield port
    try:
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
