"""SIGTERM / SIGHUP / SIGINT stop a sweep cleanly: one line saying how to resume, then --resume completes."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from cartpole_mj.simulation.outdir import LOCK_NAME
from cartpole_mj.sweep import load_spec, run_sweep
from cartpole_mj.sweep.store import rows_digest
from tests import warm
from tests.doubles import stop_signals_default

from .conftest import CLI, REPO, read_rows

SPEC = ('[sweep]\nname = "stopped"\nseed = 7\nbatch_size = 1\n[base]\nduration = 10.0\n'
        "[grid]\nm_p = [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45]\n")


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("signals") / "stopped.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def reference(spec_file: Path) -> list[dict]:
    out = spec_file.parent / "reference"
    return read_rows(run_sweep(load_spec(spec_file), out, workers=1, progress=False, quiet=True,
                               maps=False).results)


@pytest.mark.parametrize("sig", [signal.SIGTERM, pytest.param(signal.SIGHUP, marks=pytest.mark.slow),
                                 pytest.param(signal.SIGINT, marks=pytest.mark.slow)])
def test_a_signalled_sweep_says_how_to_resume_and_resume_completes(spec_file: Path, reference: list[dict],
                                                                   tmp_path: Path, sig: int) -> None:
    out = tmp_path / "out"
    cmd = [*CLI, "sweep", str(spec_file), "--out", str(out), "--workers", "2", "--no-progress", "--no-maps"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = warm.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=stop_signals_default)
    try:
        # a condition, not a deadline that sends the signal anyway: on a loaded machine the driver's
        # forkserver warm-up took over 60 s, the signal then came before the first chunk (the stop
        # then interrupted the pool's start-up: a traceback, "0 finished chunks"); the bound is liveness
        deadline = time.monotonic() + 300
        while not list((out / "parts").glob("chunk-*.parquet")):
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "no finished chunk within 300 s"
            time.sleep(0.01)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    assert signal.Signals(sig).name in lines[0] and "--resume" in lines[0] and str(out) in lines[0]
    left = [p.name for p in out.rglob("*")]
    assert not [n for n in left if n.endswith(".tmp") or n == LOCK_NAME], left
    parts = list((out / "parts").glob("chunk-*.parquet"))
    assert 1 <= len(parts) < 8  # stopped before the end
    resume = [*cmd[:-4], "--workers", "1", "--no-progress", "--no-maps", "--resume"]  # one worker: quicker
    done = warm.run(resume, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert rows_digest(read_rows(out / "results.parquet")) == rows_digest(reference)
