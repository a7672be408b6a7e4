"""The default run's recording in rerun's web viewer, in headless Chromium, checked from screenshots.

One page load of ``cartpole-mj view --web`` (the slow part: the Wasm viewer ingests 5.6 MB and draws
with SwiftShader) serves every check:

1. at 1280x720 (the smallest size), then 1440x900 and 1920x1080 (the page re-lays out, no
   reload), every view of the default blueprint must show coloured data pixels inside its
   rectangle (computed from the blueprint's shares, :func:`chromium.view_rects`) below its title
   bar: the frame, grid and text of an empty view are grey; at 1280x720 the switch log must also
   show its switch row (:func:`chromium.switch_row_pixels`);
2. the deliberate failure: a blueprint whose ``(x_p, x_p_dot)`` view points at an entity path with
   no data is sent to the same viewer, and the check must report exactly that view as empty
   while the others stay drawn.

Annotated screenshots (view rectangles, pixel counts) are written to ``tmp_path`` (printed with
``-s``). Marked ``browser`` (deselected by default; CI runs ``pytest -m browser``). Measured on
2 cores shared with other jobs (load average about 22): every view drawn at the three sizes 129 s
after the page opened; the first test 183 s. Without Chromium the tests skip, unless
``CARTPOLE_MJ_REQUIRE_BROWSER=1`` (CI), which turns the skip into a failure.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cartpole_mj.cli import main
from cartpole_mj.viz.blueprint import default_blueprint
from tests.doubles import sigint_default
from tests.viz.chromium import (
    SWITCH_ROW_PIXELS,
    Chromium,
    annotate,
    chromium_executable,
    empty_views,
    switch_row_pixels,
    view_pixels,
    view_rects,
)

pytestmark = pytest.mark.browser

SIZES = [(1280, 720), (1440, 900), (1920, 1080)]
"""The smallest size first: the page opens at 1280x720, where every view must be drawn and the
switch row of the log visible; then 1440x900 and 1920x1080 (a resize, no reload)."""

LOAD_TIMEOUT = 600.0
"""Seconds allowed for the viewer to ingest and draw the recording (a loaded CI machine)."""
BROKEN_VIEW = "x_p [m]: orbit (6.9)"


def _need_chromium() -> None:
    if chromium_executable() is None:
        if os.environ.get("CARTPOLE_MJ_REQUIRE_BROWSER") == "1":
            pytest.fail("CARTPOLE_MJ_REQUIRE_BROWSER=1 but no Chromium (apt-get install -y chromium)")
        pytest.skip("no Chromium (apt-get install -y chromium)")


@pytest.fixture(scope="module")
def default_recording(tmp_path_factory) -> Path:
    """``cartpole-mj run --rerun FILE.rrd``: the default run (30 s, switch at 11.808 s)."""
    path = tmp_path_factory.mktemp("browser") / "default.rrd"
    assert main(["run", "--rerun", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def browser():
    _need_chromium()
    with Chromium() as chromium:
        yield chromium


def _save(image, blueprint, path: Path) -> None:
    counts = {name: n for name, (n, _) in view_pixels(image, blueprint).items()}
    h, w = image.shape[:2]
    annotate(image, view_rects(blueprint, (w, h)), path, counts)
    print(f"screenshot: {path}")


def _broken_blueprint():
    """The default blueprint with one view pointed at an entity path that holds nothing."""
    import rerun.blueprint as rrb

    bp = default_blueprint()
    geometry = bp.root_container.contents[0].contents[1]
    phases = geometry.contents[2]
    assert phases.contents[0].name == BROKEN_VIEW
    empty = rrb.Spatial2DView(name=BROKEN_VIEW, origin="/no_such_entity")
    geometry.contents = [*geometry.contents[:2], rrb.Horizontal(empty, phases.contents[1]),
                         *geometry.contents[3:]]
    return bp


def _start(args: list[str]) -> tuple[subprocess.Popen, str]:
    """Start ``cartpole-mj ARGS`` and return it with the URL it prints."""
    proc = subprocess.Popen([sys.executable, "-m", "cartpole_mj.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=os.getcwd(), start_new_session=True,
                            preexec_fn=sigint_default)
    end = time.monotonic() + 120
    for line in proc.stdout:
        if line.startswith("rerun web viewer: "):
            return proc, line.split(": ", 1)[1].strip()
        if time.monotonic() > end:
            break
    proc.kill()
    raise AssertionError(f"no URL printed; stderr: {proc.stderr.read()}")


def _stop(proc: subprocess.Popen) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _served_page_draws(browser, url: str, blueprint, path: Path) -> list[str]:
    page = browser.page(SIZES[0])
    try:
        page.open(url)
        shot = page.shoot_until(lambda im: not empty_views(im, blueprint), timeout=LOAD_TIMEOUT, poll=5.0)
        _save(shot.image, blueprint, path)
        return empty_views(shot.image, blueprint)
    finally:
        page.close()


def test_view_web_renders_every_view_and_an_emptied_view_is_caught(default_recording, browser, tmp_path):
    """``cartpole-mj view --web FILE.rrd`` (as a user runs it), one page load for every check."""
    import rerun as rr
    from rerun.chunk import RrdReader

    from cartpole_mj.viz.rerun_log import APPLICATION_ID
    from cartpole_mj.viz.web import free_port

    blueprint = default_blueprint()
    web, grpc = free_port(), free_port()
    proc, url = _start(["view", "--web", str(default_recording), "--web-port", str(web),
                        "--grpc-port", str(grpc)])
    try:
        assert url.startswith(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}")
        listening = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
        assert f"127.0.0.1:{web} " in listening and f"127.0.0.1:{grpc} " in listening  # loopback only
        assert f"0.0.0.0:{web} " not in listening
        page = browser.page(SIZES[0])
        try:
            start = time.monotonic()
            page.open(url)
            loaded = page.shoot_until(lambda im: not empty_views(im, blueprint), timeout=LOAD_TIMEOUT,
                                      poll=5.0)
            missing = empty_views(loaded.image, blueprint)
            assert loaded.done, f"not drawn after {loaded.seconds:.0f} s: {missing}"
            # at the smallest size the log shows the switch row (the stabiliser's blue text) in full
            shot = page.shoot_until(lambda im: switch_row_pixels(im, blueprint) >= SWITCH_ROW_PIXELS,
                                    timeout=60.0)
            _save(shot.image, blueprint, tmp_path / "switch_row_1280x720.png")
            assert switch_row_pixels(shot.image, blueprint) >= SWITCH_ROW_PIXELS
            for size in SIZES:
                page.resize(size)
                shot = page.shoot_until(lambda im: not empty_views(im, blueprint), timeout=180.0)
                _save(shot.image, blueprint, tmp_path / f"default_{size[0]}x{size[1]}.png")
                assert shot.image.shape[:2] == (size[1], size[0])
                assert shot.done, f"{size}: views without data: {empty_views(shot.image, blueprint)}"
            print(f"every view drawn {time.monotonic() - start:.0f} s after opening the page")

            # the deliberate failure: the same check on a blueprint with an emptied view, sent to
            # the file's own recording (a new recording id would open a second, empty recording)
            broken = _broken_blueprint()
            (entry,) = RrdReader(default_recording).recordings()
            rec = rr.RecordingStream(APPLICATION_ID, recording_id=entry.recording_id)
            rec.connect_grpc(f"rerun+http://127.0.0.1:{grpc}/proxy")
            rec.send_blueprint(broken, make_active=True)
            rec.flush()
            shot = page.shoot_until(lambda im: empty_views(im, broken) == [BROKEN_VIEW], timeout=120)
            _save(shot.image, broken, tmp_path / "broken.png")
            assert empty_views(shot.image, broken) == [BROKEN_VIEW], view_pixels(shot.image, broken)
            assert empty_views(shot.image, blueprint) != []  # the default blueprint's check fails too
        finally:
            page.close()
    finally:
        code = _stop(proc)
    assert code == 130  # Ctrl-C ends the server: one line, 128 + SIGINT
    listening = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
    assert f":{web} " not in listening  # Ctrl-C stopped the server too


def test_run_web_streams_a_live_run(browser, tmp_path):
    from cartpole_mj.viz.web import free_port

    web, grpc = free_port(), free_port()
    rrd = tmp_path / "live.rrd"
    proc, url = _start(["run", "--duration", "13", "--web", "--web-port", str(web), "--grpc-port", str(grpc),
                        "--rerun", str(rrd)])
    try:
        # 13 s: the run switches to the stabiliser (11.808 s), so every view has data
        assert _served_page_draws(browser, url, default_blueprint(), tmp_path / "run_web.png") == []
    finally:
        code = _stop(proc)
    assert code == 130  # Ctrl-C ends the server: one line, 128 + SIGINT
    assert rrd.is_file() and rrd.stat().st_size > 100_000
