"""Look at rerun's web viewer the way a person does: headless Chromium, screenshots, view regions.

- :class:`Chromium` drives a headless Chromium over the DevTools protocol (software GL,
  SwiftShader) with a fixed viewport, and :meth:`Chromium.shoot_until` polls screenshots until a
  condition holds (the viewer streams and draws for tens of seconds on 2 cores).
- :func:`view_rects` computes each view's rectangle from the blueprint's container tree and its
  shares, the way egui_tiles lays them out (gaps between tiles, the viewer's top bar and the
  collapsed time panel around them).
- :func:`drawn_pixels` counts, inside a view's rectangle below its title bar, pixels that are
  coloured (the viewer's frame, grid, axes and text are grey; every series, trail, lane and
  log line of the recording is drawn in colour).
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cartpole_mj.viz.blueprint import CARTPOLE_VIEW

TOP_BAR = 36
"""Height [px] of the viewer's top bar (measured on 0.41 screenshots)."""
TIME_PANEL = 30
"""Height [px] of the collapsed time panel at the bottom (``collapse_panels=True``)."""
GAP = 1
"""Gap [px] between tiles."""
TITLE_BAR = 28
"""Height [px] of a view's title bar."""


def chromium_executable() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _wait_http(url: str, seconds: float) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            urllib.request.urlopen(url, timeout=1).close()
            return True
        except OSError:
            time.sleep(0.2)
    return False


def decode_png(data: bytes) -> np.ndarray:
    """(height, width, 3) uint8 RGB of a PNG."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


@dataclass
class Shot:
    image: np.ndarray
    seconds: float
    done: bool


class Chromium:
    """A headless Chromium with a DevTools port (a context manager)."""

    def __init__(self) -> None:
        from cartpole_mj.viz.web import free_port

        exe = chromium_executable()
        if exe is None:
            raise RuntimeError("no Chromium (apt-get install -y chromium)")
        self.port = free_port()
        self._profile = tempfile.TemporaryDirectory(prefix="cartpole_mj_chromium_")
        self.proc = subprocess.Popen(
            [exe, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--hide-scrollbars", "--mute-audio", f"--remote-debugging-port={self.port}",
             f"--user-data-dir={self._profile.name}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if not _wait_http(f"http://127.0.0.1:{self.port}/json/version", 30):
            self.close()
            raise RuntimeError("Chromium did not start")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self._profile.cleanup()

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def page(self, size: tuple[int, int]) -> Page:
        """A new tab with a ``size`` viewport (close it with :meth:`Page.close`)."""
        base = f"http://127.0.0.1:{self.port}/json"
        request = urllib.request.Request(f"{base}/new?about:blank", method="PUT")
        tab = json.load(urllib.request.urlopen(request))
        return Page(tab, base, size)


class Page:
    """One Chromium tab driven over its DevTools websocket (synchronously)."""

    def __init__(self, tab: dict, base: str, size: tuple[int, int]) -> None:
        from websockets.sync.client import connect

        self._tab, self._base = tab, base
        self._ws = connect(tab["webSocketDebuggerUrl"], max_size=2**28, open_timeout=30).__enter__()
        self._id = 0
        self.size = size
        self.call("Page.enable")
        self.resize(size)

    def call(self, method: str, **params: object) -> dict:
        self._id += 1
        self._ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv(timeout=120))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def resize(self, size: tuple[int, int]) -> None:
        """Set the viewport (the page re-lays out without reloading)."""
        self.size = size
        self.call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1,
                  mobile=False)

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def screenshot(self, retries: int = 10) -> np.ndarray:
        """The viewport as RGB; retried while the tab is between renderers (a heavy page's load
        can briefly detach it: "Not attached to an active page")."""
        for attempt in range(retries + 1):
            try:
                data = self.call("Page.captureScreenshot", format="png")["data"]
                return decode_png(base64.b64decode(data))
            except RuntimeError:
                if attempt == retries:
                    raise
                time.sleep(2.0)
        raise AssertionError("unreachable")

    def shoot_until(self, done: Callable[[np.ndarray], bool], timeout: float = 240.0, poll: float = 3.0,
                    settle: int = 1) -> Shot:
        """Screenshot every ``poll`` s until ``done(image)`` holds on ``settle + 1`` consecutive shots
        or ``timeout`` passes (then the last shot, with ``done=False``)."""
        start = time.monotonic()
        streak = 0
        while True:
            time.sleep(poll)
            image = self.screenshot()
            elapsed = time.monotonic() - start
            streak = streak + 1 if done(image) else 0
            if streak > settle:
                return Shot(image, elapsed, True)
            if elapsed > timeout:
                return Shot(image, elapsed, False)

    def close(self) -> None:
        self._ws.close()
        with contextlib.suppress(OSError):
            urllib.request.urlopen(f"{self._base}/close/{self._tab['id']}").close()


# -- where the views are ---------------------------------------------------------------------------

def _split(lo: float, hi: float, shares: list[float] | None, n: int) -> list[tuple[float, float]]:
    weights = np.ones(n) if not shares else np.asarray(shares, dtype=float)
    free = (hi - lo) - GAP * (n - 1)
    edges = lo + np.concatenate([[0.0], np.cumsum(weights / weights.sum() * free)])
    return [(edges[i] + GAP * i, edges[i + 1] + GAP * i) for i in range(n)]


def view_rects(blueprint, size: tuple[int, int]) -> dict[str, tuple[int, int, int, int]]:
    """``view name -> (x0, y0, x1, y1)`` of every view of ``blueprint`` (Horizontal/Vertical
    containers with shares, views) in a ``size`` viewport."""
    import rerun.blueprint as rrb
    from rerun.blueprint.components import ContainerKind

    w, h = size
    out: dict[str, tuple[int, int, int, int]] = {}

    def walk(node, x0: float, y0: float, x1: float, y1: float) -> None:
        if isinstance(node, rrb.View):
            out[str(node.name)] = (round(x0), round(y0), round(x1), round(y1))
            return
        items = list(node.contents)
        if node.kind == ContainerKind.Horizontal:
            for item, (a, b) in zip(items, _split(x0, x1, node.column_shares, len(items)), strict=True):
                walk(item, a, y0, b, y1)
        elif node.kind == ContainerKind.Vertical:
            for item, (a, b) in zip(items, _split(y0, y1, node.row_shares, len(items)), strict=True):
                walk(item, x0, a, x1, b)
        else:
            raise ValueError(f"view_rects handles Horizontal/Vertical containers, not {node.kind}")

    walk(blueprint.root_container, 0, TOP_BAR, w, h - TIME_PANEL)
    return out


SKIP_TOP = {"TextLog": TITLE_BAR + 42}
"""Rows [px] skipped at the top of a view: its title bar, and a text log's column header (the
viewer highlights the active timeline's column name in blue)."""
MIN_PIXELS = {"3D": 100}
"""Coloured pixels a view must show to count as drawn (default :data:`DEFAULT_MIN_PIXELS`), by view
kind: a 3D view (one a user adds) is small; a legend alone (series without data) has ~150."""
MIN_PIXELS_BY_NAME = {CARTPOLE_VIEW: 150}
"""The same by view name, before the kind: the cart-pole side view is mostly grey and black (its
coloured pixels are the red track limits and their labels, the pole's tip: ~330 at 1280x720)."""
DEFAULT_MIN_PIXELS = 300


def view_kinds(blueprint) -> dict[str, str]:
    """``view name -> class identifier`` ("TimeSeries", "2D", "3D", "StateTimeline", "TextLog")."""
    import rerun.blueprint as rrb

    out: dict[str, str] = {}

    def walk(node) -> None:
        if isinstance(node, rrb.View):
            out[str(node.name)] = node.class_identifier
        else:
            for item in node.contents:
                walk(item)

    walk(blueprint.root_container)
    return out


def view_pixels(image: np.ndarray, blueprint) -> dict[str, tuple[int, int]]:
    """``view name -> (coloured pixels, pixels needed)`` for every view of ``blueprint``."""
    h, w = image.shape[:2]
    rects = view_rects(blueprint, (w, h))
    kinds = view_kinds(blueprint)
    return {name: (drawn_pixels(image, rect, SKIP_TOP.get(kinds[name], TITLE_BAR)),
                   MIN_PIXELS_BY_NAME.get(name, MIN_PIXELS.get(kinds[name], DEFAULT_MIN_PIXELS)))
            for name, rect in rects.items()}


def empty_views(image: np.ndarray, blueprint) -> list[str]:
    """Views of ``blueprint`` that show no data in ``image``."""
    return [name for name, (n, need) in view_pixels(image, blueprint).items() if n < need]


SWITCH_ROW_PIXELS = 400
"""Blue text pixels the switch log must show for its switch row to count as visible (the row
``switch to stabilize at t = ... s: theta = ...`` has about 1000 at 1280x720; half a row, cut by
the view's bottom edge, has fewer)."""


def switch_row_pixels(image: np.ndarray, blueprint) -> int:
    """Pixels of the stabiliser's blue (the switch message's colour) inside the switch log's view,
    below its title bar and column header (a row cut by the view's bottom edge has fewer)."""
    h, w = image.shape[:2]
    rects = view_rects(blueprint, (w, h))
    kinds = view_kinds(blueprint)
    (name,) = [n for n, k in kinds.items() if k == "TextLog"]
    x0, y0, x1, y1 = rects[name]
    region = image[y0 + SKIP_TOP["TextLog"]:y1, x0 + 4:x1 - 4].astype(int)
    if region.size == 0:
        return 0
    r, g, b = region[..., 0], region[..., 1], region[..., 2]
    return int(np.count_nonzero((b > 150) & (b - r > 60) & (b - g > 25)))


def drawn_pixels(image: np.ndarray, rect: tuple[int, int, int, int], skip_top: int = TITLE_BAR) -> int:
    """Coloured pixels (saturation > 0.35, value > 0.25) inside ``rect`` below its title bar."""
    x0, y0, x1, y1 = rect
    region = image[y0 + skip_top + 2:y1 - 3, x0 + 4:x1 - 4].astype(float) / 255.0
    if region.size == 0:
        return 0
    mx, mn = region.max(axis=2), region.min(axis=2)
    sat = np.where(mx > 0, (mx - mn) / np.maximum(mx, 1e-9), 0.0)
    return int(np.count_nonzero((sat > 0.35) & (mx > 0.25)))


def annotate(image: np.ndarray, rects: dict[str, tuple[int, int, int, int]], path: Path,
             counts: dict[str, int] | None = None) -> None:
    """Save ``image`` with the view rectangles (and pixel counts) drawn on it, for a person to check."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img)
    for name, (x0, y0, x1, y1) in rects.items():
        draw.rectangle([x0, y0, x1 - 1, y1 - 1], outline=(255, 0, 255), width=2)
        if counts is not None:
            draw.text((x0 + 8, y1 - 16), f"{counts.get(name, 0)} px", fill=(255, 0, 255))
    img.save(path)
