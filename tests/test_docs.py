"""Docs that cannot drift: the numbers the README and docs/ report against their commands, no test counts
or times written by hand, one Quickstart text for the README, the site and CI.

The checker is ``.ci/docs_numbers.py`` (docs/guide/docs.md): a number followed by
``<!-- measured: NAME KEYS -->`` is compared with what the command ``NAME`` of ``docs/measured.toml``
prints. This module checks the fast entries (in this process); CI checks the ``ci = true`` ones too
(``python .ci/docs_numbers.py --all``). The site's layout (code blocks wrap, tables fit) is checked in
Chromium by ``tests/test_docs_site.py`` (marker ``browser``).
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load_checker():
    spec = importlib.util.spec_from_file_location("docs_numbers", REPO / ".ci" / "docs_numbers.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("docs_numbers", module)
    spec.loader.exec_module(module)
    return module


dn = _load_checker()
REGISTRY = dn.load_registry()
MARKS = dn.collect(REPO)
FAST = sorted({m.name for m in MARKS if m.name in REGISTRY and not REGISTRY[m.name].ci})


# --- the checker itself -------------------------------------------------------------------------------------


def test_parse_takes_the_numbers_before_each_mark():
    text = ("switch at **11.808 s**<!-- measured: run switch_time --> on MuJoCo, "
            "8.563<!-- measured: run-snf switch_time -->\n"
            "`K = [-50.7416, -7.7460]`<!-- measured: design lqr.K -->; r1 = 0.0276 and fig4_13\n"
            "```\nan example: 1.0<!-- measured: nothing x -->\n```\n"
            "| cell | -2.67 ± 1.08j<!-- measured: design p.0, p.1 --> |\n"
            "write `<!-- measured: NAME KEYS -->` after the number\n")
    marks = dn.parse_marks(text, "x.md")
    assert [(m.line, m.name, m.keys) for m in marks] == [
        (1, "run", ("switch_time",)), (1, "run-snf", ("switch_time",)), (2, "design", ("lqr.K",)),
        (6, "design", ("p.0", "p.1"))]  # the mark inside the code block is an example
    # the second mark sees only the text after the first one; digits of names (r1, fig4_13) are no numbers
    assert marks[1].texts == ("8.563",)
    assert marks[2].texts == ("-50.7416", "-7.7460")
    assert marks[3].texts == ("-2.67", "1.08")
    assert dn.parse_marks("r1 = 0.0276, fig4_13_full 3.5x<!-- measured: a k -->")[0].texts == ("0.0276",)


@pytest.mark.parametrize("text, value, ok", [
    ("11.808", 11.80800001, True), ("11.808", 11.8084, True), ("11.808", 11.8086, False),
    ("11.808", 11.807, False), ("-7.7460", -7.745966692414669, True), ("7.7460", -7.745966692414669, False),
    ("0.0", -1e-14, True), ("618.9", 618.94, True), ("618.9", 618.96, False), ("3", 3.4, True),
    ("3.8e-1", 0.3804, True), ("3.8e-1", 0.39, False), ("7.2e-3", 0.00721, True),
    ("1.0", float("nan"), False),
])
def test_same_compares_to_the_printed_digits(text, value, ok):
    assert dn.same(text, value) is ok


def test_lookup_paths_lists_selectors_and_factors():
    data = {"lqr": {"K": [1.0, [2.0, 3.0]]}, "ok": True, "name": "a",
            "rows": [{"x": 0.25, "s": "a", "t": 1}, {"x": 0.5, "s": "b", "t": 1}]}
    assert dn.lookup(data, "lqr.K") == [1.0, 2.0, 3.0]
    assert dn.lookup(data, "rows.0.x*100") == [25.0]
    assert dn.lookup(data, "rows.s=b.x") == dn.lookup(data, "rows.t=1&s=b.x") == [0.5]
    for bad in ("lqr.L", "rows.3.x", "ok", "name", "lqr", "rows.t=1.x", "rows.s=c.x", "lqr.s=a", "rows.x"):
        with pytest.raises(dn.MarkError):
            dn.lookup(data, bad)


def test_a_drifted_number_is_reported_with_its_place():
    registry = {"r": dn.Entry("r", ("run", "--json"), False)}
    marks = dn.parse_marks("a 11.808 b<!-- measured: r t -->\nc 1.2, 3.4<!-- measured: r v -->", "page.md")
    outputs = {("run", "--json"): {"t": 11.9, "v": [1.2, 3.4]}}
    assert dn.check(marks, registry, outputs) == [
        "page.md:1: text says 11.808, `cartpole-mj run --json` gives 11.9 (t)"]
    with pytest.raises(dn.MarkError, match="2 values"):
        dn.check(dn.parse_marks("x 1.0<!-- measured: r v -->"), registry, outputs)
    with pytest.raises(dn.MarkError, match="not an entry"):
        dn.check(dn.parse_marks("x 1.0<!-- measured: q v -->"), registry, outputs)
    with pytest.raises(dn.MarkError, match="no 'w'"):
        dn.check(dn.parse_marks("x 1.0<!-- measured: r w -->"), registry, outputs)


@pytest.mark.parametrize("text", ["1.0<!-- measured: run -->", "1.0<!-- measured: run , -->",
                                  "no number<!-- measured: run k -->", "1<!-- measured:  k -->",
                                  "1<!-- measured: run a b -->", "1<!-- measured: run|x k -->",
                                  "1<!-- measured: run--x k -->", "1<!-- measured: run k[0] -->"])
def test_malformed_marks_are_errors(text):
    with pytest.raises(dn.MarkError):
        dn.parse_marks(text)


def test_every_mark_names_an_entry_and_every_entry_is_used():
    from cartpole_mj.cli import SUBCOMMANDS

    assert len(MARKS) >= 30, "the README's and the results pages' measured numbers lost their marks"
    assert not [m.where for m in MARKS if m.name not in REGISTRY], "marks naming no docs/measured.toml entry"
    assert set(REGISTRY) == {m.name for m in MARKS}, "docs/measured.toml has entries no page uses"
    for entry in REGISTRY.values():
        assert entry.command[0] in SUBCOMMANDS, f"[{entry.name}]: unknown subcommand {entry.command[0]!r}"
        assert "--json" in entry.command, f"[{entry.name}]: the command must print JSON (--json)"
    # the thesis defaults and the design are checked by the default suite, not only by CI
    assert {"design", "run", "run-snf", "run-robust"} <= set(FAST)


# --- the repository's numbers -------------------------------------------------------------------------------


@pytest.mark.runs_commands
@pytest.mark.parametrize("name", FAST)
def test_documented_numbers_match_their_command(name):
    """Every number marked with a fast entry in README.md, DEVELOPERS.md and docs/ reads what the
    entry's command prints (the ``ci = true`` entries: ``.ci/run``)."""
    problems = dn.check([m for m in MARKS if m.name == name], REGISTRY)
    assert not problems, "\n".join(problems)


HAND_COUNTS = re.compile(r"\b\d[\d,]* (?:tests|passed)\b"
                         r"|\btests? (?:suite )?\(?\d+(?:\.\d+)?(?:-\d+(?:\.\d+)?)? ?min\b")


def test_no_page_states_test_counts_or_suite_times_by_hand():
    """pytest prints the count and the time (CI shows them); a number written by hand goes stale."""
    pages = [REPO / "README.md", REPO / "DEVELOPERS.md", *sorted((REPO / "docs").rglob("*.md"))]
    found = [f"{p.relative_to(REPO)}:{i}: {line.strip()[:100]}" for p in pages
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if HAND_COUNTS.search(line)]
    assert not found, "\n".join(found)


def _quickstart_blocks(readme: str) -> list[str]:
    section = readme.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    section = section.split("More commands", 1)[0]
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", section, flags=re.S)]


def test_quickstart_has_two_commands_and_ci_runs_them():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    install, tests = _quickstart_blocks(readme)
    assert install.startswith("python3.11 -m venv .venv && .venv/bin/pip install -e \".[dev]\"")
    assert tests.startswith(".venv/bin/python -m pytest")
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    assert tests in ci, f"CI does not run the README's test command {tests!r}"
    assert ".ci/docs_numbers.py --all" in ci, "CI no longer checks the measured-ci: numbers"


def test_the_site_home_page_is_the_readme_introduction():
    """docs/index.md includes the README's Quickstart (pymdownx.snippets), so the two cannot differ."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    index = (REPO / "docs" / "index.md").read_text(encoding="utf-8")
    assert '--8<-- "README.md:intro"' in index
    start, end = readme.index("--8<-- [start:intro]"), readme.index("--8<-- [end:intro]")
    assert start < readme.index("## Quickstart") < end
    assert "Quickstart" not in index, "docs/index.md has its own Quickstart again: edit README.md instead"
    mkdocs = (REPO / "mkdocs.yml").read_text(encoding="utf-8")
    assert "pymdownx.snippets" in mkdocs and "check_paths: true" in mkdocs


def test_strays_lists_unmarked_copies_of_marked_numbers(tmp_path):
    (tmp_path / "a.md").write_text("switch 11.808<!-- measured: run switch_time -->\n"
                                   "again 11.808 s, and 3.5 (too short to tell)\n", encoding="utf-8")
    marks = dn.collect(tmp_path, ["*.md"])
    assert dn.strays(marks, tmp_path, ["*.md"]) == [
        "a.md:2: 11.808: again 11.808 s, and 3.5 (too short to tell)"]
