"""Screenshots of the default blueprint in rerun's web viewer, and its time to first draw.

Usage (from the repository root; needs Chromium, ``apt-get install -y chromium``)::

    PYTHONPATH=$PWD .venv/bin/python experiments/viewer_screenshots.py \
        [--run "run --robust"] [--sizes 1280x720,1440x900,1920x1080] [--out docs/figures] [--no-save]

1. records ``cartpole-mj <RUN> --rerun FILE.rrd`` (or takes ``--rrd FILE``),
2. serves it as ``cartpole-mj view --web`` does (:func:`cartpole_mj.viz.web.serve_web`, without the
   full-rate entities; ``--web-full``: everything),
3. opens the page in headless Chromium (software GL) at the first size and polls a screenshot every
   ``--poll`` s until every view of the default blueprint shows data
   (:func:`tests.viz.chromium.empty_views`, the browser test's check) on two shots in a row: the
   **time to first draw** printed is the time of the first of them, from the page's navigation,
4. resizes the same page to each size, waits until every view is drawn again and writes
   ``<out>/viewer_<W>x<H>.png``.

Prints one line per size (with the height [px] the upright pole is drawn at in the cart-pole view,
:func:`pole_pixels`) and, with ``--json``, a JSON object at the end. ``--measure PNG...`` prints
that height for saved screenshots (any version's: the view is found by its name).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.append(str(ROOT))  # after PYTHONPATH: measure the package it names


def _size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def pole_pixels(image, blueprint) -> int | None:
    """Height [px] of the pole's tip above the track in the cart-pole view of a screenshot (the run's
    last frame: the pole upright): the row of the tip's disc (the mode's colour, blue or orange)
    minus the track's row (the row with the most mid-grey pixels: the track line, drawn ``0x808080``
    and anti-aliased lighter when thin). ``None`` without both."""
    import numpy as np

    from tests.viz.chromium import TITLE_BAR, view_rects

    rects = {k: r for k, r in view_rects(blueprint, (image.shape[1], image.shape[0])).items()
             if k.startswith("cart-pole on the track")}
    if not rects:
        return None
    (x0, y0, x1, y1), = rects.values()
    region = image[y0 + TITLE_BAR + 2:y1 - 3, x0 + 4:x1 - 4, :3].astype(int)
    tip = np.zeros(region.shape[:2], bool)
    for color in ((0x3D, 0x8B, 0xE8), (0xE8, 0xA3, 0x3D)):
        tip |= np.abs(region - np.array(color)).sum(axis=2) < 60
    grey = ((np.ptp(region, axis=2) < 10) & (region.max(axis=2) > 90)
            & (region.max(axis=2) < 200)).sum(axis=1)
    if not tip.any() or grey.max() < 20:
        return None
    track = float(np.nonzero(grey == grey.max())[0].mean())  # the middle of a thick line
    return round(track - float(np.nonzero(tip)[0].mean()))


def _measure(paths: list[str]) -> int:
    from cartpole_mj.viz.blueprint import default_blueprint
    from tests.viz.chromium import decode_png

    for p in paths:
        image = decode_png(Path(p).read_bytes())
        print(f"{p}: pole drawn {pole_pixels(image, default_blueprint())} px tall")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="run --robust", help="cartpole-mj arguments that make the recording")
    ap.add_argument("--rrd", type=Path, help="use this recording instead of making one")
    ap.add_argument("--sizes", default="1280x720,1440x900,1920x1080")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    ap.add_argument("--prefix", default="viewer")
    ap.add_argument("--no-save", action="store_true", help="only measure the time to first draw")
    ap.add_argument("--poll", type=float, default=2.0, help="seconds between screenshots")
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--web-full", action="store_true",
                    help="send every entity, as `view --web --web-full` (default: as `view --web`)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--measure", nargs="+", metavar="PNG",
                    help="only print the pole's drawn height in these screenshots")
    a = ap.parse_args(argv)
    if a.measure:
        return _measure(a.measure)
    import signal

    # SIGTERM (and SIGINT, ignored in background jobs) end the run through the finally blocks:
    # no web viewer or Chromium left behind
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    signal.signal(signal.SIGINT, signal.default_int_handler)

    from cartpole_mj.viz.blueprint import default_blueprint
    from cartpole_mj.viz.web import serve_web
    from tests.viz.chromium import Chromium, decode_png, empty_views

    sizes = [_size(s) for s in a.sizes.split(",")]
    tmp = tempfile.TemporaryDirectory(prefix="cartpole_mj_shots_")
    rrd = a.rrd
    if rrd is None:
        rrd = Path(tmp.name) / "run.rrd"
        cmd = [sys.executable, "-m", "cartpole_mj.cli", *shlex.split(a.run), "--rerun", str(rrd)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    blueprint = default_blueprint()
    report: dict[str, object] = {"rrd_bytes": rrd.stat().st_size, "run": a.run if a.rrd is None else str(rrd)}
    try:  # what `cartpole-mj view --web` leaves out (older versions of the package send everything)
        from cartpole_mj.viz.rerun_log import FULL_RATE_ENTITIES
        drop = {} if a.web_full else {"drop_entities": [f"/{e}" for e in FULL_RATE_ENTITIES]}
    except ImportError:
        drop = {}
    report["sent"] = "everything" if not drop else "without the full-rate entities"
    pole_px: dict[str, int | None] = {}
    report["pole_px"] = pole_px
    with serve_web([rrd], web_port=0, grpc_port=0, **drop) as viewer, Chromium() as chromium:
        page = chromium.page(sizes[0])
        try:
            import base64

            start = time.monotonic()
            page.open(viewer.local_url())
            first = None
            from tests.viz.chromium import view_kinds

            views = list(view_kinds(blueprint))
            drawn_at: dict[str, float] = {}
            while True:
                time.sleep(a.poll)
                elapsed = time.monotonic() - start
                image = page.screenshot()
                for name in set(views) - set(empty_views(image, blueprint)):
                    drawn_at.setdefault(name, round(elapsed, 1))
                if not empty_views(image, blueprint):
                    if first is not None:
                        break
                    first = elapsed
                else:
                    first = None
                if elapsed > a.timeout:
                    from tests.viz.chromium import annotate, view_pixels, view_rects

                    a.out.mkdir(parents=True, exist_ok=True)
                    counts = {k: n for k, (n, _) in view_pixels(image, blueprint).items()}
                    failed = a.out / f"{a.prefix}_timeout.png"
                    annotate(image, view_rects(blueprint, sizes[0]), failed, counts)
                    print(f"not drawn after {elapsed:.0f} s: {empty_views(image, blueprint)} "
                          f"(screenshot {failed})", file=sys.stderr)
                    return 1
            report["first_draw_s"] = round(first, 1)
            report["view_first_drawn_s"] = dict(sorted(drawn_at.items(), key=lambda kv: kv[1]))
            print(f"{sizes[0][0]}x{sizes[0][1]}: every view drawn {first:.1f} s after opening the page "
                  f"(recording {report['rrd_bytes'] / 1e6:.1f} MB)", flush=True)
            for w, h in sizes:
                page.resize((w, h))
                shot = page.shoot_until(lambda im: not empty_views(im, blueprint), timeout=180.0,
                                        poll=a.poll)
                if not shot.done:
                    print(f"{w}x{h}: views without data: {empty_views(shot.image, blueprint)}",
                          file=sys.stderr)
                    return 1
                if not a.no_save:
                    a.out.mkdir(parents=True, exist_ok=True)
                    path = a.out / f"{a.prefix}_{w}x{h}.png"
                    data = page.call("Page.captureScreenshot", format="png")["data"]
                    decode_png(base64.b64decode(data))  # a complete PNG
                    path.write_bytes(base64.b64decode(data))
                    print(f"{w}x{h}: {path}", flush=True)
                pole = pole_pixels(shot.image, blueprint)
                pole_px[f"{w}x{h}"] = pole
                print(f"{w}x{h}: pole drawn {pole} px tall in the cart-pole view", flush=True)
        finally:
            page.close()
    if a.json:
        print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
