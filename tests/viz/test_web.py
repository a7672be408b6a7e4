"""Serving rerun's web viewer (no browser here: tests/viz/test_viewer_browser.py opens the pages)."""

from __future__ import annotations

import socket
import subprocess
import time
import urllib.parse
import urllib.request

import pytest

from cartpole_mj.cli import main
from cartpole_mj.viz import web
from tests import warm


def _listening() -> str:
    return subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout


def test_serves_on_loopback_and_stops(tmp_path):
    rrd = tmp_path / "a.rrd"
    assert main(["run", "--duration", "0.2", "--plant", "snf", "--rerun", str(rrd), "--json"]) == 0
    with web.serve_web([rrd], web_port=0, grpc_port=0) as viewer:
        listening = _listening()
        for port in (viewer.web_port, viewer.grpc_port):
            assert f"127.0.0.1:{port} " in listening and f"0.0.0.0:{port} " not in listening
        page = urllib.request.urlopen(f"http://127.0.0.1:{viewer.web_port}/", timeout=10).read()
        assert b"<html" in page.lower()  # the viewer's page
        query = urllib.parse.parse_qs(urllib.parse.urlparse(viewer.url).query)
        assert query["url"] == [f"rerun+http://127.0.0.1:{viewer.grpc_port}/proxy"]
        pid = viewer.process.pid
    assert viewer.process.poll() is not None
    time.sleep(0.5)
    assert f":{viewer.web_port} " not in _listening()
    with pytest.raises(ProcessLookupError):
        import os

        os.killpg(pid, 0)  # the whole process group is gone


def test_taken_port_is_an_input_error(tmp_path, capsys):
    rrd = tmp_path / "a.rrd"
    rrd.write_bytes(b"")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["view", "--web", str(rrd), "--web-port", str(port), "--grpc-port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--web-port: cannot listen on 127.0.0.1:{port}" in err[0]
    assert main(["view", "--web", str(rrd), "--web-port", "70000"]) == 2
    assert "--web-port: 70000 is not a TCP port" in capsys.readouterr().err
    assert main(["view", "--web", str(rrd), "--bind", "192.0.2.1", "--web-port", "0"]) == 2  # not local
    assert "--bind: cannot listen on 192.0.2.1" in capsys.readouterr().err


def test_spawn_without_display_fails_fast(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    import rerun as rr

    def no_spawn(*a, **k):  # the check comes first: no viewer is started (which waited 25 s)
        raise AssertionError("a viewer was spawned")

    monkeypatch.setattr(rr, "spawn", no_spawn)
    rrd = tmp_path / "live.rrd"
    assert main(["run", "--duration", "0.2", "--plant", "snf", "--spawn", "--rerun", str(rrd)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--spawn: no display" in err[0] and "--web" in err[0]
    assert not rrd.exists()  # nothing written
    assert main(["run", "--duration", "0.2", "--spawn", "--web"]) == 2
    assert "--web" in capsys.readouterr().err
    rec = tmp_path / "x.rrd"
    assert main(["view", str(rec)]) == 2  # missing file checked first
    rec.write_bytes(b"")
    assert main(["view", str(rec)]) == 2
    assert "cartpole-mj view --web" in capsys.readouterr().err


def test_has_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert web.has_display() is False
    monkeypatch.setenv("DISPLAY", ":0")
    assert web.has_display() is True


def _serve_and_signal(args: list[str], sig: int) -> tuple[int, list[str], str]:
    """Start ``cartpole-mj ARGS`` (a web viewer), wait for its 'serving' line, send ``sig``; returns
    the exit status, the stderr lines and the stdout."""
    import sys

    from tests.doubles import stop_signals_default

    proc = warm.Popen([sys.executable, "-m", "cartpole_mj.cli", *args], stdout=subprocess.PIPE,
                      stderr=subprocess.PIPE, text=True, preexec_fn=stop_signals_default)
    try:
        seen = []
        for line in proc.stdout:  # bounded by the viewer's own start timeout (30 s)
            seen.append(line)
            if line.startswith("serving; press Ctrl-C"):
                break
        assert seen and seen[-1].startswith("serving"), "".join(seen) + proc.stderr.read()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err.strip().splitlines(), "".join(seen) + out


@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_view_web_ends_on_a_stop_signal_with_one_line(signame, tmp_path):
    import signal

    from cartpole_mj.viz.web import free_port

    sig = signal.Signals[signame]
    rrd = tmp_path / "a.rrd"
    assert main(["run", "--duration", "0.2", "--plant", "snf", "--rerun", str(rrd), "--json"]) == 0
    web_port = free_port()
    code, err, out = _serve_and_signal(["view", "--web", str(rrd), "--web-port", str(web_port),
                                        "--grpc-port", "0"], sig)
    reason = "interrupted (Ctrl-C)" if sig == signal.SIGINT else f"interrupted ({signame})"
    assert code == 128 + sig and err == [f"cartpole-mj: web viewer stopped: {reason}"], (code, err, out)
    assert f":{web_port} " not in _listening()  # the server went with it


def test_run_web_ends_on_sigterm_with_one_line(tmp_path):
    import signal

    code, err, _ = _serve_and_signal(["run", "--duration", "0.2", "--plant", "snf", "--web",
                                      "--web-port", "0", "--grpc-port", "0"], signal.SIGTERM)
    assert code == 128 + signal.SIGTERM and err == ["cartpole-mj: web viewer stopped: interrupted (SIGTERM)"]


def test_the_port_check_ignores_time_wait_and_refuses_a_live_listener() -> None:
    """A viewer stopped a moment ago leaves its connections in TIME-WAIT: the port is free for a new
    server (which binds with SO_REUSEADDR), so the check must not call it in use; a port with a live
    listener is refused with one message naming the option (loopback only)."""
    import socket as _socket

    from cartpole_mj.viz.web import WebViewerError, _check_port

    server = _socket.socket()
    server.setsockopt(_socket.SOL_SOCKET, _socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    with pytest.raises(WebViewerError, match="--web-port"):
        _check_port("127.0.0.1", port, "--web-port")
    client = _socket.create_connection(("127.0.0.1", port))
    conn, _ = server.accept()
    conn.close()  # the server side closes first: its end of the connection is in TIME-WAIT
    client.close()
    server.close()
    _check_port("127.0.0.1", port, "--web-port")  # free for a new server


def test_view_web_sends_the_display_entities_only_and_keeps_the_file(tmp_path):
    """``view --web`` serves a copy without the full-rate entities (the default blueprint draws their
    display envelope); the file keeps every row; ``--web-full`` serves the file itself."""
    import argparse
    import io

    from cartpole_mj.cli.view import serve_from_args
    from cartpole_mj.viz.rerun_log import FULL_RATE_ENTITIES, PLOTS
    from cartpole_mj.viz.rrd_read import read_recording

    rrd = tmp_path / "a.rrd"
    assert main(["run", "--duration", "0.3", "--plant", "snf", "--rerun", str(rrd), "--json"]) == 0
    before = rrd.read_bytes()
    args = argparse.Namespace(bind="127.0.0.1", web_port=0, grpc_port=0, web_full=False)
    with serve_from_args(args, [rrd], out=io.StringIO()) as viewer:
        (served,) = viewer.served
        assert served != rrd and served.is_file()
        sent = read_recording(served)
        assert not {f"/{e}" for e in FULL_RATE_ENTITIES} & set(sent)
        assert {f"/{e}/{c}" for e, p in PLOTS.items() for c in p.columns if c != "Hd"} <= set(sent)
        assert served.stat().st_size < len(before)
    assert not served.exists()  # the copy goes with the server
    assert rrd.read_bytes() == before
    assert len(read_recording(rrd)["/state"]["time"]) == 301
    args.web_full = True
    with serve_from_args(args, [rrd], out=io.StringIO()) as viewer:
        assert viewer.served == [rrd]


def test_display_copy_failure_is_one_error(tmp_path):
    from cartpole_mj.viz.web import WebViewerError, display_copies

    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    with pytest.raises(WebViewerError, match=r"FILE\.rrd: cannot prepare"):
        display_copies([bad], ["/state"], tmp_path)


def test_a_port_0_is_never_the_other_servers_port(monkeypatch) -> None:
    """``--grpc-port 0`` next to an explicit ``--web-port N``: the OS may hand out ``N`` again (a port
    just released); the free port chosen skips the ports already taken by the same call."""
    import cartpole_mj.viz.web as web

    handed = iter([5000, 5000, 5001])

    class FakeSocket:
        def __init__(self, *_: object) -> None:
            self.port = next(handed)

        def __enter__(self) -> FakeSocket:
            return self

        def __exit__(self, *_: object) -> None:
            pass

        def bind(self, _: object) -> None:
            pass

        def getsockname(self) -> tuple[str, int]:
            return ("127.0.0.1", self.port)

    monkeypatch.setattr(web.socket, "socket", FakeSocket)
    assert web.free_port("127.0.0.1", exclude={5000}) == 5001
