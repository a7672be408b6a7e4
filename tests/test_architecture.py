"""The package's layers (docs/guide/architecture.md) and what importing it costs.

* the import-linter contracts of ``pyproject.toml`` hold (``lint-imports``, also run by ``.ci/run``),
  and they fail on an upward import planted inside a function in a copy of the package;
* no import cycle inside ``cartpole_mj``, counting imports written inside functions (grimp's graph);
* ``import cartpole_mj`` loads neither the trajectory optimiser nor dm_control, rerun, MuJoCo,
  python-control or scipy's signal and optimisation packages (the entry point loads on first use);
* the package root holds only its public face.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cartpole_mj"
LINT = Path(sys.executable).with_name("lint-imports")
PUBLIC_FACE = {"__init__.py", "results.py"}


def _lint(cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([str(LINT), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=120)


def test_the_contracts_hold() -> None:
    out = _lint(ROOT, ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout


PLANTED = [
    ("core/energy.py", "from cartpole_mj.compose.simulate import simulate"),
    ("controllers/lqr.py", "import mujoco"),
    ("plant/snf.py", "from cartpole_mj.design.lqr import lqr_design"),
]
"""Upward imports planted inside a function, each in another module (and layer)."""


def test_a_planted_upward_import_inside_a_function_breaks_the_contract(tmp_path: Path) -> None:
    """All three planted in one copy of the package, one ``lint-imports`` run: each is reported (the
    linter lists every illegal import of a broken contract, not only the first)."""
    shutil.copytree(PACKAGE, tmp_path / "cartpole_mj", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    for module, planted in PLANTED:
        target = tmp_path / "cartpole_mj" / module
        target.write_text(target.read_text() + f"\n\ndef _planted() -> None:\n    {planted}  # noqa\n")
    out = _lint(tmp_path, tmp_path)
    assert out.returncode != 0
    assert "BROKEN" in out.stdout
    for module, planted in PLANTED:
        name = "cartpole_mj." + module.replace("/", ".").removesuffix(".py")
        imported = planted.split()[1]
        assert any(name in line and imported in line for line in out.stdout.splitlines()), out.stdout


def _cycles(graph: grimp.ImportGraph, modules: set[str]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    for start in sorted(modules):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.find_modules_directly_imported_by(start) & modules)))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        m = stack.pop()
                        on.discard(m)
                        comp.append(m)
                        if m == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
            elif child not in index:
                index[child] = low[child] = len(index)
                stack.append(child)
                on.add(child)
                work.append((child, iter(sorted(graph.find_modules_directly_imported_by(child) & modules))))
            elif child in on:
                low[node] = min(low[node], index[child])
    return out


def test_no_import_cycle_counting_imports_inside_functions() -> None:
    graph = grimp.build_graph("cartpole_mj", cache_dir=None)
    # a package's __init__ importing its own children is not a cycle of the layers
    modules = {m for m in graph.modules if m != "cartpole_mj"}
    assert _cycles(graph, modules) == []
    # grimp counts imports inside functions: one known lazy import is in the graph
    assert "cartpole_mj.compose.optimal_swingup" in graph.find_modules_directly_imported_by(
        "cartpole_mj.compose.laws")


def test_importing_the_package_is_light() -> None:
    code = ("import sys, cartpole_mj\n"
            "heavy = [m for m in sys.modules if m.split('.')[0] in ('dm_control', 'rerun', 'control', "
            "'mujoco', 'matplotlib') or m in ('scipy.signal', 'scipy.optimize') "
            "or m.startswith(('cartpole_mj.design.trajopt', 'cartpole_mj.design.knot_model'))]\n"
            "print(heavy)\n"
            "from cartpole_mj import RunConfig, simulate\n"  # the library entry point, loaded on first use
            "from cartpole_mj.design import lqr_design\n"
            "print(simulate.__module__, RunConfig.__name__, lqr_design.__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    loaded = "cartpole_mj.compose.simulate RunConfig cartpole_mj.design.lqr"
    assert out.stdout.split("\n")[:2] == ["[]", loaded]


def test_the_root_holds_only_the_public_face() -> None:
    files = {p.name for p in PACKAGE.iterdir() if p.is_file() and p.suffix == ".py"}
    assert files == PUBLIC_FACE


def test_every_public_module_is_in_the_api_reference() -> None:
    """docs/api/<layer>.md (one page per layer) names every public module, so a new module cannot be
    missing from the reference."""
    listed = set()
    for page in (ROOT / "docs" / "api").glob("*.md"):
        listed |= {line.split()[1] for line in page.read_text().splitlines() if line.startswith("::: ")}
    missing = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = rel.parts
        if path.name.startswith("_") or parts[1] == "cli":
            continue
        module = ".".join(parts)
        if module not in listed:
            missing.append(module)
    assert missing == []
