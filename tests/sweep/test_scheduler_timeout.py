"""--scheduler against a peer that accepts and never speaks: one line within --connect-timeout."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cartpole_mj.cli import main

SPEC = '[sweep]\nname = "silent"\nbatch_size = 2\n[base]\nduration = 0.05\n[grid]\nm_p = [0.1, 0.2]\n'


@pytest.fixture()
def silent_peer() -> Iterator[str]:
    """A loopback TCP server that accepts every connection and never sends a byte."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    srv.settimeout(0.1)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(2)
        for c in held:
            c.close()
        srv.close()


@pytest.mark.parametrize("resume", [False, True])
def test_a_silent_scheduler_is_one_line_and_leaves_nothing(silent_peer: str, tmp_path: Path, resume: bool,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "silent.toml"
    spec.write_text(SPEC)
    out = tmp_path / "new" / "out"
    argv = ["sweep", str(spec), "--out", str(out), "--scheduler", silent_peer, "--connect-timeout", "1",
            "--no-progress", "--no-maps", *(["--resume"] if resume else [])]
    t0 = time.monotonic()
    assert main(argv) == 2
    assert time.monotonic() - t0 < 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and silent_peer in err[0] and "--connect-timeout 1 s" in err[0], err
    assert not (tmp_path / "new").exists()
    # nothing left behind: the same sweep runs locally without --resume
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress", "--no-maps"]) == 0


@pytest.mark.parametrize("value", ["0", "-1", "nan", "1e12"])
def test_connect_timeout_is_validated(tmp_path: Path, value: str, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "silent.toml"
    spec.write_text(SPEC)
    with pytest.raises(SystemExit) as exc:
        main(["sweep", str(spec), "--connect-timeout", value])
    assert exc.value.code == 2 and "--connect-timeout" in capsys.readouterr().err
