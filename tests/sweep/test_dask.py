"""A real local Dask cluster (scheduler + 2 workers as separate processes on 127.0.0.1)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cartpole_mj.cli import main

from .conftest import SMOKE, read_rows
from .test_sweep import _same


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def cluster(tmp_path: Path) -> Iterator[str]:
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = (tmp_path / "dask.log").open("w")
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=log, stderr=log)]
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                 "--no-nanny", "--no-dashboard", "--local-directory", str(tmp_path / f"w{i}"),
                 "--name", f"w{i}"], stdout=log, stderr=log))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(address, timeout="2s") as client:
                    client.wait_for_workers(2, timeout=30)
                    assert len(client.scheduler_info()["workers"]) == 2
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()


def test_sweep_on_a_local_dask_cluster_matches_the_local_run(cluster: str, tmp_path: Path,
                                                             smoke_reference: list[dict]) -> None:
    out = tmp_path / "dask"
    assert main(["sweep", str(SMOKE), "--out", str(out), "--scheduler", cluster, "--no-progress",
                 "--no-maps"]) == 0
    _same(read_rows(out / "results.parquet"), smoke_reference)


def test_unreachable_scheduler_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    port = _free_port()
    code = main(["sweep", str(SMOKE), "--out", str(tmp_path / "x"), "--scheduler",
                 f"tcp://127.0.0.1:{port}", "--no-progress"])
    assert code == 2
    assert "--scheduler" in capsys.readouterr().err


def test_dask_gives_the_rows_of_the_local_run_failed_runs_included(cluster: str, tmp_path: Path) -> None:
    from cartpole_mj.sweep import load_spec, run_sweep

    from .test_engines import FAILURES, _assert_same_rows

    spec = load_spec(FAILURES)
    local = read_rows(run_sweep(spec, tmp_path / "local", workers=1, progress=False, quiet=True,
                                maps=False).results)
    dask = read_rows(run_sweep(spec, tmp_path / "dask", scheduler=cluster, progress=False, quiet=True,
                               maps=False).results)
    assert any(r["error"] for r in dask) and any(not r["error"] for r in dask)
    _assert_same_rows(local, dask, exact=True)
