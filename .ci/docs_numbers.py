"""Check the numbers the README and the docs report against the commands that produce them.

A number that comes from a command carries a mark right after it, an HTML comment (invisible on
GitHub and in the MkDocs site) naming an entry of ``docs/measured.toml`` and the keys of that entry's
JSON output that the text shows::

    switches at **11.808 s**<!-- measured: run switch_time --> on MuJoCo
    `K_LQR = [-50.7416, -7.7460, -11.1672, -8.7544]`<!-- measured: design lqr.K -->

``docs/measured.toml`` gives each name its command (a ``cartpole-mj`` subcommand printing one JSON
object). Keys are comma-separated paths into that object (``a.b``, ``rows.0.x`` for the first row,
``rows.name=lqr.x`` for the one row whose ``name`` is ``lqr``, ``&`` joining conditions; a key may end in
``*F`` to scale, e.g. ``*100`` for a percentage). The keys' values, flattened in order (a list counts
as its elements), are compared with the last numbers written before the mark on its line (after the
previous mark of the line, if any), to the digits the text prints: ``11.808`` checks the value
rounded to 3 decimals, ``3.8e-1`` to 2 significant digits. Marks inside fenced code blocks or inline
code are examples and are skipped. (The mark holds no ``|``, which would split a table cell, no ``--``, which
ends an HTML comment for CommonMark, and no ``[...]``, which Markdown reads as a link even there:
hence the names and the dotted paths.)

Entries of ``docs/measured.toml`` without ``ci = true`` are checked by the default test suite
(``tests/test_docs.py``) and must take seconds; ``ci = true`` ones (dm_control scores, plans) are
checked by CI only (``.ci/run`` calls this script with ``--all``).

Usage::

    python .ci/docs_numbers.py            # the fast entries (what the default suite checks)
    python .ci/docs_numbers.py --all      # every entry, ci = true too (what CI checks)
    python .ci/docs_numbers.py --list     # the marks and their commands, nothing run
    python .ci/docs_numbers.py --strays   # unmarked copies of marked numbers (a report)

Exit 0 if every number matches, 1 if one differs (each mismatch printed as ``FILE:LINE``), 2 if a
mark is malformed, names no entry, or its key is missing from the output.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import re
import shlex
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FILES = ("README.md", "DEVELOPERS.md", "docs/**/*.md")

REGISTRY = REPO / "docs" / "measured.toml"
MARK = re.compile(r"<!--\s*measured:\s*(?P<body>.*?)\s*-->")
# a number standing alone: not the digit of a name (r1, fig4_13) nor part of a longer number or version;
# an imaginary part (1.08j) counts as its number
NUMBER = re.compile(r"(?<![\w.])[-+\u2212]?\d+(?:\.\d+)?(?:[eE][-+\u2212]?\d+)?(?=j\b|(?!\w|\.\d))")
KEY = re.compile(r"^(?P<path>[A-Za-z_][\w.=&-]*?)"
                 r"(?:\s*\*\s*(?P<factor>[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?))?$")


class MarkError(ValueError):
    """A malformed mark, an unknown name, a command that failed or a key its output lacks."""


@dataclass(frozen=True)
class Entry:
    """One command of ``docs/measured.toml``."""

    name: str
    command: tuple[str, ...]  # after ``cartpole-mj``
    ci: bool


def load_registry(path: Path = REGISTRY) -> dict[str, Entry]:
    """The named commands of ``docs/measured.toml``."""
    import tomllib

    data = tomllib.loads(path.read_text(encoding="utf-8"))
    entries: dict[str, Entry] = {}
    for name, table in data.items():
        if not isinstance(table, dict) or set(table) - {"command", "ci"} or "command" not in table:
            raise MarkError(f"{path.name}: [{name}] needs `command = \"...\"` (and optionally `ci = true`)")
        entries[name] = Entry(name, _argv(str(table["command"])), bool(table.get("ci", False)))
    return entries


@dataclass(frozen=True)
class Mark:
    """One ``measured`` mark and the numbers of text it checks."""

    file: str
    line: int
    name: str
    keys: tuple[str, ...]
    texts: tuple[str, ...]  # the numbers as written, in order

    @property
    def where(self) -> str:
        return f"{self.file}:{self.line}"


def _argv(command: str) -> tuple[str, ...]:
    argv = tuple(shlex.split(command))
    if argv[:1] == ("cartpole-mj",):
        argv = argv[1:]
    if not argv:
        raise MarkError("no command")
    return argv


def parse_marks(text: str, file: str = "<text>") -> list[Mark]:
    """Every mark of a Markdown text, with the numbers before it.

    Lines inside fenced code blocks and marks inside inline code are skipped (shown, not checked).

    Raises
    ------
    MarkError
        A mark without ``NAME KEYS``, or with no number before it.
    """
    marks: list[Mark] = []
    fence = ""
    for lineno, line in enumerate(text.splitlines(), start=1):
        opener = re.match(r"\s*(`{3,}|~{3,})", line)
        if opener and (not fence or opener.group(1).startswith(fence)):
            fence = "" if fence else opener.group(1)
            continue
        if fence:  # a mark shown inside a code block is an example, not a mark
            continue
        start = 0
        # a mark written inside `inline code` is shown, not checked (the numbers there still count)
        masked = re.sub(r"`[^`]*`", lambda c: " " * len(c.group(0)), line)
        for m in MARK.finditer(masked):
            before = MARK.sub(" ", line[start:m.start()])
            start = m.end()
            if any(bad in m.group("body") for bad in ("--", "|", "[", "]")):
                raise MarkError(f"{file}:{lineno}: mark {m.group(0)!r}: no '--' (ends a comment for "
                                "CommonMark), '|' (splits a table cell) or '[ ]' (a link) in a mark")
            name, _, keys = m.group("body").partition(" ")
            key_list = tuple(k.strip() for k in keys.split(",") if k.strip())
            bad_key = any(KEY.match(k) is None for k in key_list)
            if not re.fullmatch(r"[\w.-]+", name) or not key_list or bad_key:
                raise MarkError(f"{file}:{lineno}: mark {m.group(0)!r}: "
                                "want <!-- measured: NAME KEY[, KEY] -->")
            numbers = tuple(n.replace("\u2212", "-") for n in NUMBER.findall(before))
            if not numbers:
                raise MarkError(f"{file}:{lineno}: mark {m.group(0)!r} follows no number")
            marks.append(Mark(file, lineno, name, key_list, numbers))
    return marks


def collect(root: Path = REPO, patterns: Iterable[str] = FILES) -> list[Mark]:
    """The marks of every Markdown file of the repository (README, DEVELOPERS, docs/)."""
    marks: list[Mark] = []
    seen: set[Path] = set()
    for pattern in patterns:
        for path in sorted(root.glob(pattern)):
            if path in seen or not path.is_file():
                continue
            seen.add(path)
            marks += parse_marks(path.read_text(encoding="utf-8"), str(path.relative_to(root)))
    return marks


def run_command(argv: tuple[str, ...]) -> object:
    """Run ``cartpole-mj ARGV`` in this process and parse the JSON object it prints."""
    from cartpole_mj.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    if code != 0:
        raise MarkError(f"cartpole-mj {shlex.join(argv)}: exit {code}: {err.getvalue().strip()[-500:]}")
    try:
        return json.loads(out.getvalue())
    except json.JSONDecodeError as exc:
        raise MarkError(f"cartpole-mj {shlex.join(argv)}: output is not one JSON object ({exc})") from None


def lookup(data: object, key: str) -> list[float]:
    """The numbers at ``key`` (``a.b.0``, ``rows.k=v.x``, optional ``*factor``) of a parsed JSON object,
    flattened."""
    m = KEY.match(key.strip())
    if m is None:
        raise MarkError(f"bad key {key!r}")
    value = data
    for part in m.group("path").split("."):
        try:
            if "=" in part:  # field=value&field=value: the one row of a list that matches
                conditions = [c.split("=", 1) for c in part.split("&")]
                rows = [r for r in value if all(str(r.get(k)) == v for k, v in conditions)]  # type: ignore[union-attr]
                if len(rows) != 1:
                    raise MarkError(f"key {key!r}: {len(rows)} rows match {part}")
                value = rows[0]
            elif part.isdigit() and isinstance(value, list):
                value = value[int(part)]
            else:
                value = value[part]  # type: ignore[index]
        except (KeyError, IndexError, TypeError, ValueError, AttributeError):
            raise MarkError(f"key {key!r}: no {part!r} in the output") from None
    factor = float(m.group("factor")) if m.group("factor") else 1.0
    flat: list[float] = []

    def walk(v: object) -> None:
        if isinstance(v, bool) or v is None or isinstance(v, str | dict):
            raise MarkError(f"key {key!r}: {v!r} is not a number")
        if isinstance(v, list | tuple):
            for item in v:
                walk(item)
        else:
            flat.append(float(v) * factor)  # type: ignore[arg-type]

    walk(value)
    return flat


def same(text: str, value: float) -> bool:
    """Whether ``value`` printed to the digits of ``text`` reads ``text``."""
    if not math.isfinite(value):
        return False
    t = text.lstrip("+")
    if "e" in t.lower():
        mantissa = t.lower().split("e")[0]
        digits = len(mantissa.split(".")[1]) if "." in mantissa else 0
        return float(f"{value:.{digits}e}") == float(t)
    digits = len(t.split(".")[1]) if "." in t else 0
    printed = f"{value:.{digits}f}"
    return float(printed) == float(t) and (printed.startswith("-") == t.startswith("-") or float(t) == 0.0)


def check(marks: list[Mark], registry: dict[str, Entry],
          outputs: dict[tuple[str, ...], object] | None = None) -> list[str]:
    """Run each distinct command once and compare; the list of mismatches (empty: all match)."""
    outputs = {} if outputs is None else outputs
    problems: list[str] = []
    for mark in marks:
        if mark.name not in registry:
            raise MarkError(f"{mark.where}: {mark.name!r} is not an entry of docs/measured.toml")
        command = registry[mark.name].command
        if command not in outputs:
            outputs[command] = run_command(command)
        values: list[float] = []
        for key in mark.keys:
            try:
                values += lookup(outputs[command], key)
            except MarkError as exc:
                raise MarkError(f"{mark.where}: cartpole-mj {shlex.join(command)}: {exc}") from None
        if len(values) > len(mark.texts):
            raise MarkError(f"{mark.where}: {len(values)} values for {', '.join(mark.keys)} but only "
                            f"{len(mark.texts)} numbers before the mark")
        texts = mark.texts[len(mark.texts) - len(values):]
        for text, value in zip(texts, values, strict=True):
            if not same(text, value):
                problems.append(f"{mark.where}: text says {text}, `cartpole-mj {shlex.join(command)}` "
                                f"gives {value!r} ({', '.join(mark.keys)})")
    return problems


def strays(marks: list[Mark], root: Path = REPO, patterns: Iterable[str] = FILES) -> list[str]:
    """Lines that quote a marked number of 4 or more digits (``11.808``) without a mark of their own:
    copies that would not be caught if the number changed (a report; nothing fails on it)."""
    numbers = {t for m in marks for t in m.texts if sum(c.isdigit() for c in t) >= 4}
    marked = {(m.file, m.line) for m in marks}
    found: list[str] = []
    for pattern in patterns:
        for path in sorted(root.glob(pattern)):
            rel = str(path.relative_to(root))
            for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
                if (rel, lineno) in marked:
                    continue
                hits = sorted(numbers & set(NUMBER.findall(line)))
                if hits:
                    found.append(f"{rel}:{lineno}: {', '.join(hits)}: {line.strip()[:90]}")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--all", action="store_true", help="check the ci = true entries too")
    parser.add_argument("--list", action="store_true", help="list the marks, run nothing")
    parser.add_argument("--strays", action="store_true",
                        help="list unmarked copies of marked numbers (4+ digits) on other lines, run nothing")
    args = parser.parse_args(argv)
    try:
        registry = load_registry()
        marks = collect()
        unknown = sorted({f"{m.where}: {m.name}" for m in marks if m.name not in registry})
        if unknown:
            raise MarkError("marks naming no entry of docs/measured.toml: " + "; ".join(unknown))
        unused = sorted(set(registry) - {m.name for m in marks})
        if unused:
            raise MarkError(f"entries of docs/measured.toml no mark uses: {', '.join(unused)}")
    except MarkError as exc:
        print(f"docs_numbers: error: {exc}", file=sys.stderr)
        return 2
    if args.strays:
        for line in strays(marks):
            print(line)
        return 0
    marks = [m for m in marks if args.all or not registry[m.name].ci]
    if args.list:
        for m in marks:
            entry = registry[m.name]
            print(f"{m.where}: {' '.join(m.texts)} <- cartpole-mj {shlex.join(entry.command)} : "
                  f"{', '.join(m.keys)}{'  (CI)' if entry.ci else ''}")
        return 0
    names = sorted({m.name for m in marks})
    print(f"docs_numbers: {len(marks)} marks, {len(names)} commands", flush=True)
    problems: list[str] = []
    try:
        for name in names:
            print(f"  {name}: cartpole-mj {shlex.join(registry[name].command)}", flush=True)
            problems += check([m for m in marks if m.name == name], registry)
    except MarkError as exc:
        print(f"docs_numbers: error: {exc}", file=sys.stderr)
        return 2
    for p in problems:
        print(p)
    print(f"docs_numbers: {len(marks)} marks, {len(problems)} mismatches")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.path.insert(0, str(REPO))
    sys.exit(main())
