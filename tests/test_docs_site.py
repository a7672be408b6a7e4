"""The documentation site as a reader sees it: code blocks wrap, tables fit (headless Chromium).

Builds the site (``mkdocs build --strict``, the ``[docs]`` extra) into a temporary directory, opens every
page at 1440x900 and 1920x1080 and asserts that no code block runs past its box and no table is wider
than the content column (docs/stylesheets/extra.css makes both so). Marker ``browser``: CI runs it with
``pytest -m browser`` (``CARTPOLE_MJ_REQUIRE_BROWSER=1`` turns a missing Chromium or MkDocs into a
failure).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.browser

OVERFLOW_JS = """(() => { const out = [];
  document.querySelectorAll('.md-content table').forEach((t, i) => {
    const box = t.closest('.md-typeset__scrollwrap') || t.parentElement;
    if (t.scrollWidth > box.clientWidth + 1)
      out.push(`table ${i} (${(t.rows[0] || {}).innerText?.replace(/\\s+/g, ' ').slice(0, 50)}): `
               + `${t.scrollWidth} px in ${box.clientWidth} px`); });
  document.querySelectorAll('.md-content pre > code').forEach((c, i) => {
    if (c.scrollWidth > c.clientWidth + 1)
      out.push(`code block ${i} (${c.innerText.slice(0, 50)}): `
               + `${c.scrollWidth} px in ${c.clientWidth} px`); });
  return JSON.stringify(out); })()"""


def _require(what: str) -> None:
    if os.environ.get("CARTPOLE_MJ_REQUIRE_BROWSER") == "1":
        pytest.fail(f"CARTPOLE_MJ_REQUIRE_BROWSER=1 but {what}")
    pytest.skip(what)


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent)) or shutil.which("mkdocs")
    if mkdocs is None:
        _require('no mkdocs (pip install -e ".[docs]")')
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(out)], cwd=REPO,
                          capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
                          timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


@pytest.mark.parametrize("size", [(1440, 900), (1920, 1080)], ids=["1440x900", "1920x1080"])
def test_code_blocks_wrap_and_tables_fit(site: Path, size: tuple[int, int]) -> None:
    from tests.viz.chromium import Chromium, chromium_executable

    if chromium_executable() is None:
        _require("no Chromium (apt-get install -y chromium)")
    pages = [p for p in sorted(site.rglob("*.html")) if p.name != "404.html" and "assets" not in p.parts]
    assert len(pages) > 30
    problems: list[str] = []
    with Chromium() as browser:
        page = browser.page(size)
        try:
            for path in pages:
                page.open(path.as_uri())
                end = time.monotonic() + 30
                while page.call("Runtime.evaluate", expression="document.readyState")["result"]["value"] \
                        != "complete" and time.monotonic() < end:
                    time.sleep(0.1)
                found = json.loads(page.call("Runtime.evaluate", expression=OVERFLOW_JS)["result"]["value"])
                problems += [f"{path.relative_to(site)}: {f}" for f in found]
        finally:
            page.close()
    assert not problems, f"at {size[0]}x{size[1]}:\n" + "\n".join(problems)
