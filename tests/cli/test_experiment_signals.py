"""`experiment` on SIGTERM / SIGHUP / SIGINT: finished experiments kept, none half-written, one line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cartpole_mj.cli import main
from tests import warm
from tests.doubles import stop_signals_default

REPO = Path(__file__).resolve().parents[2]
CONFIG = """
title = "short stabiliser check"
[run]
mode = "stabilizer"
duration = {duration}
x0 = {{ theta_deg = 10.0, theta_dot = 0.0 }}
[[variants]]
label = "LQR"
stabilizer = "lqr"
"""


def _configs(tmp_path: Path, durations: tuple[float, ...]) -> list[Path]:
    paths = []
    for i, d in enumerate(durations):
        p = tmp_path / f"exp{i}.toml"
        p.write_text(CONFIG.format(duration=d))
        paths.append(p)
    return paths


def _entries(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob("*")) if out.exists() else []


def test_sigterm_between_experiments(tmp_path: Path) -> None:
    first, second = _configs(tmp_path, (0.5, 300.0))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = warm.Popen([sys.executable, "-m", "cartpole_mj.cli", "experiment", str(first), str(second),
                       "--out", str(out), "--no-png"], env=env, stdout=subprocess.DEVNULL,
                      stderr=subprocess.PIPE, text=True, preexec_fn=stop_signals_default)
    try:
        deadline = time.monotonic() + 60
        while not (out / "exp0" / "metrics.json").exists() and time.monotonic() < deadline:
            assert proc.poll() is None
            time.sleep(0.01)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0] and "1 of 2" in lines[0], lines
    assert str(second) in lines[0] and str(first) not in lines[0]  # how to run the rest
    assert _entries(out) == ["exp0", "exp0/exp0.rrd", "exp0/metrics.json"]  # no staging directory left
    assert json.loads((out / "exp0" / "metrics.json").read_text())["name"] == "exp0"


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGINT])
def test_a_signal_while_writing_leaves_the_previous_results(tmp_path: Path, sig: int,
                                                            monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    import cartpole_mj.viz.rerun_log as rerun_log

    # a suite run under nohup inherits SIGHUP ignored, which the command respects: restore the default
    previous = signal.signal(sig, signal.SIG_DFL)
    try:
        _signal_while_writing(tmp_path, sig, monkeypatch, capsys, rerun_log)
    finally:
        signal.signal(sig, previous)


def _signal_while_writing(tmp_path: Path, sig: int, monkeypatch: pytest.MonkeyPatch,
                          capsys: pytest.CaptureFixture[str], rerun_log: object) -> None:
    (cfg,) = _configs(tmp_path, (0.2,))
    out = tmp_path / "out"
    dead = subprocess.Popen(["true"])
    dead.wait()
    (out / f".exp0.{dead.pid}.tmp" / "exp0").mkdir(parents=True)  # left by a kill -9
    assert main(["experiment", str(cfg), "--out", str(out), "--no-png"]) == 0
    before = {p: (out / p).read_bytes() for p in _entries(out) if (out / p).is_file()}
    capsys.readouterr()

    def half_then_signal(traj: object, path: Path, **_: object) -> None:
        Path(path).write_bytes(b"half a recording")
        os.kill(os.getpid(), sig)

    monkeypatch.setattr(rerun_log, "log_trajectory", half_then_signal)
    assert main(["experiment", str(cfg), "--out", str(out), "--no-png"]) == 128 + sig
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and signal.Signals(sig).name in err[0] and str(cfg) in err[0], err
    assert {p: (out / p).read_bytes() for p in _entries(out) if (out / p).is_file()} == before
    assert _entries(out) == ["exp0", "exp0/exp0.rrd", "exp0/metrics.json"]


def test_a_full_disk_while_writing_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    import errno

    import cartpole_mj.viz.rerun_log as rerun_log

    (cfg,) = _configs(tmp_path, (0.2,))
    out = tmp_path / "out"

    def full(traj: object, path: Path, **_: object) -> None:
        Path(path).write_bytes(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(rerun_log, "log_trajectory", full)
    assert main(["experiment", str(cfg), "--out", str(out), "--no-png"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out / "exp0") in err[0] and "No space left" in err[0], err
    assert _entries(out) == []
