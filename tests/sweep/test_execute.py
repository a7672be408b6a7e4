"""The local pool: workers die with their driver, and the forkserver runs single-threaded BLAS."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

import psutil

from tests import warm

from .conftest import CLI, REPO


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.Error:  # gone, or a zombie
        return []


def _busy(p: psutil.Process) -> bool:
    try:
        return p.cpu_percent(0.05) > 10
    except psutil.Error:
        return False


def _cmdline(p: psutil.Process) -> str:
    try:
        return " ".join(p.cmdline())
    except psutil.Error:
        return ""


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:
            pass
    return out


def test_kill_9_of_the_driver_leaves_no_process_behind(tmp_path: Path) -> None:
    spec = tmp_path / "long.toml"
    spec.write_text('[sweep]\nname = "long"\nbatch_size = 1\n[base]\nduration = 60.0\n'
                    '[grid]\nm_p = [0.1, 0.2, 0.3, 0.4]\n')
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = warm.Popen([*CLI, "sweep", str(spec), "--out", str(tmp_path / "out"), "--workers", "2",
                       "--no-progress", "--no-maps"], env=env, stdout=subprocess.DEVNULL,
                      stderr=subprocess.DEVNULL)
    children: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            children = _descendants(proc.pid)
            # forkserver + resource tracker + 2 workers, the workers busy in their chunk
            busy = [c for c in children if _busy(c)]
            if len(children) >= 4 and len(busy) >= 1:
                break
            time.sleep(0.2)
        assert len(children) >= 4, [_cmdline(c) for c in _alive(children)]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5
        while _alive(children) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _alive(children)
        assert not left, [(p.pid, _cmdline(p)) for p in left]
    finally:  # never leave orphans behind, even when the test fails
        for p in _alive(children + _descendants(proc.pid)):
            with contextlib.suppress(psutil.Error):
                p.kill()
        if proc.poll() is None:
            proc.kill()


def test_the_forkserver_and_workers_use_one_blas_thread() -> None:
    from cartpole_mj.sweep.execute import SINGLE_THREAD_ENV, local_pool

    before = dict(os.environ)
    with local_pool(1) as pool:
        worker_env = {k: pool.submit(os.getenv, k).result() for k in SINGLE_THREAD_ENV}
        servers = [c for c in _alive(psutil.Process().children()) if "forkserver" in _cmdline(c)]
        assert servers, "the pool's forkserver is a child of this process"
        server_env = servers[0].environ()  # what numpy saw when the forkserver imported it
    for var, value in SINGLE_THREAD_ENV.items():
        assert worker_env[var] == value and server_env[var] == value, var
    assert dict(os.environ) == before  # the driver's own environment is left as it was
