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

import asyncio
import base64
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

    def shoot_until(self, url: str, size: tuple[int, int], done: Callable[[np.ndarray], bool],
                    timeout: float = 150.0, poll: float = 4.0, settle: int = 1) -> Shot:
        """Open ``url`` in a ``size`` viewport; screenshot every ``poll`` s until ``done(image)``
        holds on ``settle + 1`` consecutive shots or ``timeout`` passes (the last shot is returned,
        with ``done=False``)."""
        tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json"))
        ws_url = next(t["webSocketDebuggerUrl"] for t in tabs if t.get("type") == "page")
        return asyncio.run(self._shoot(ws_url, url, size, done, timeout, poll, settle))

    async def _shoot(self, ws_url: str, url: str, size: tuple[int, int], done: Callable[[np.ndarray], bool],
                     timeout: float, poll: float, settle: int) -> Shot:
        import websockets

        async with websockets.connect(ws_url, max_size=2**28, ping_interval=None) as ws:
            ident = 0

            async def call(method: str, **params: object) -> dict:
                nonlocal ident
                ident += 1
                await ws.send(json.dumps({"id": ident, "method": method, "params": params}))
                while True:
                    msg = json.loads(await ws.recv())
                    if msg.get("id") == ident:
                        if "error" in msg:
                            raise RuntimeError(f"{method}: {msg['error']}")
                        return msg

            w, h = size
            await call("Emulation.setDeviceMetricsOverride", width=w, height=h, deviceScaleFactor=1,
                       mobile=False)
            await call("Page.enable")
            start = time.monotonic()
            await call("Page.navigate", url=url)
            streak = 0
            while True:
                await asyncio.sleep(poll)
                shot = await call("Page.captureScreenshot", format="png")
                image = decode_png(base64.b64decode(shot["result"]["data"]))
                elapsed = time.monotonic() - start
                streak = streak + 1 if done(image) else 0
                if streak > settle:
                    return Shot(image, elapsed, True)
                if elapsed > timeout:
                    return Shot(image, elapsed, False)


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
