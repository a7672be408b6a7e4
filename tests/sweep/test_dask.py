"""A real local Dask cluster (scheduler + 2 workers as separate processes on 127.0.0.1)."""

from __future__ import annotations

import json
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cartpole_mj.cli import main
from tests import warm

from .conftest import SMOKE, read_rows
from .test_sweep import _same


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """One scheduler + 2 workers for the module's tests (each test sends its own sweep to it)."""
    tmp_path = tmp_path_factory.mktemp("dask")
    # port 0: the scheduler picks a free port and writes its address to the scheduler file (no port
    # chosen here that a parallel test could take first)
    scheduler_file = tmp_path / "scheduler.json"
    log = (tmp_path / "dask.log").open("w")
    # from the warm interpreter of tests/warm.py (processes of their own, the package imported already)
    procs = [warm.python_module("distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                                "--no-dashboard", "--scheduler-file", str(scheduler_file),
                                stdout=log, stderr=log)]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() or not scheduler_file.read_text().strip().endswith("}"):
            assert procs[0].poll() is None, (tmp_path / "dask.log").read_text()
            assert time.monotonic() < deadline, "the Dask scheduler did not start in 60 s"
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        for i in range(2):
            procs.append(warm.python_module(
                "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                "--local-directory", str(tmp_path / f"w{i}"), "--name", f"w{i}", stdout=log, stderr=log))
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
        # SIGTERM to every process at once, one shared 1-s grace period (not 3 s each), then SIGKILL
        for p in reversed(procs):
            p.terminate()
        deadline = time.monotonic() + 1
        for p in procs:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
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
