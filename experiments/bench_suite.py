"""A pytest plugin that measures where the suite's CPU time goes (``-p experiments.bench_suite``).

Per test and phase (setup, call, teardown) it records the CPU time of the pytest process
(``time.process_time``) plus that of the child processes it waited for (``RUSAGE_CHILDREN``), and per
fixture the CPU time of its setup; also the CPU time of start-up to the end of collection. Each process
(the controller and every pytest-xdist worker) writes one JSON file into ``$PYTEST_CPU_DIR``;
``python experiments/bench_suite.py DIR`` prints the sums by module and by fixture. CPU times, not wall
times: they do not grow when the machine is loaded by others.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

_T0_WALL = time.time()


def _cpu() -> float:
    """This process's CPU time and its reaped children's, plus that of the warm interpreter of
    ``tests/warm.py`` and of the commands it ran (reaped by it, not by this process)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    warm = sys.modules.get("tests.warm")
    return time.process_time() + ch.ru_utime + ch.ru_stime + (warm.cpu_seconds() if warm else 0.0)


_REC: dict = {"tests": {}, "fixtures": defaultdict(float), "fixture_count": defaultdict(int)}


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    yield


def _phase(item, phase):
    start = _cpu()
    yield
    entry = _REC["tests"].setdefault(item.nodeid, {"setup": 0.0, "call": 0.0, "teardown": 0.0})
    entry[phase] += _cpu() - start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    yield from _phase(item, "setup")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    yield from _phase(item, "call")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item, nextitem):
    yield from _phase(item, "teardown")


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef, request):
    start = _cpu()
    yield
    key = f"{fixturedef.baseid or '<conftest>'}::{fixturedef.argname}[{fixturedef.scope}]"
    _REC["fixtures"][key] += _cpu() - start
    _REC["fixture_count"][key] += 1


def pytest_configure(config):
    """Count the design cache's computations (name, key, CPU time): what the session's workers
    computed, each key once if they share the cache."""
    try:
        from cartpole_mj.design import design_cache
    except ImportError:  # pragma: no cover
        return
    compute = design_cache._compute
    _REC["designs"] = []

    def timed(fn, args, kwargs, root, path, name, *rest):
        start = time.process_time()
        try:
            return compute(fn, args, kwargs, root, path, name, *rest)
        finally:
            _REC["designs"].append([name, path.stem, time.process_time() - start])

    design_cache._compute = timed


def pytest_collection_finish(session):
    _REC["collection_cpu"] = _cpu()
    _REC["collection_wall"] = time.time() - _T0_WALL
    _REC["collected"] = len(session.items)


def pytest_sessionfinish(session):
    out = os.environ.get("PYTEST_CPU_DIR")
    if not out:
        return
    _REC["total_cpu"] = _cpu()
    _REC["wall"] = time.time() - _T0_WALL
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    Path(out).mkdir(parents=True, exist_ok=True)
    Path(out, f"{worker}.json").write_text(json.dumps(_REC, default=dict))


def report(directory: str, top: int = 40) -> None:
    """Print the sums of the JSON files of ``directory``."""
    recs = {p.stem: json.loads(p.read_text()) for p in sorted(Path(directory).glob("*.json"))}
    by_module: dict = defaultdict(lambda: [0.0, 0.0, 0.0, 0])
    tests = {}
    fixtures: dict = defaultdict(float)
    counts: dict = defaultdict(int)
    for name, rec in recs.items():
        print(f"{name}: collection {rec.get('collection_cpu', 0):.1f} s CPU "
              f"({rec.get('collected', 0)} items), total {rec.get('total_cpu', 0):.1f} s CPU, "
              f"wall {rec.get('wall', 0):.1f} s")
        for nodeid, e in rec["tests"].items():
            tests[nodeid] = e
            m = by_module[nodeid.split("::")[0]]
            m[0] += e["setup"]
            m[1] += e["call"]
            m[2] += e["teardown"]
            m[3] += 1
        for k, v in rec["fixtures"].items():
            fixtures[k] += v
            counts[k] += rec["fixture_count"][k]
    designs = [d for rec in recs.values() for d in rec.get("designs", [])]
    if designs:
        keys: dict = defaultdict(list)
        for _name, key, cpu in designs:
            keys[key].append(cpu)
        dup = sum(sum(v) - v[0] for v in keys.values() if len(v) > 1)
        print(f"design computations: {len(designs)} ({len(keys)} keys), "
              f"{sum(d[2] for d in designs):.1f} s CPU; computed again: {dup:.1f} s CPU")
        for name in sorted({d[0] for d in designs}):
            sel = [d for d in designs if d[0] == name]
            print(f"  {name}: {len(sel)} computations, {len({d[1] for d in sel})} keys, "
                  f"{sum(d[2] for d in sel):.1f} s CPU")
    tot = [sum(m[i] for m in by_module.values()) for i in range(3)]
    workers = [n for n in recs if n != "main"] or ["main"]
    coll = sum(recs[n].get("collection_cpu", 0) for n in workers)
    other = sum(recs[n].get("total_cpu", 0) - recs[n].get("collection_cpu", 0) for n in workers) - sum(tot)
    print(f"\ntests: {len(tests)}; setup {tot[0]:.1f} + call {tot[1]:.1f} + teardown {tot[2]:.1f}"
          f" = {sum(tot):.1f} s CPU; worker collection/start-up {coll:.1f} s; other {other:.1f} s")
    grand = sum(tot) + coll
    print(f"\nby module (top {top}): setup call teardown total share tests")
    for mod, m in sorted(by_module.items(), key=lambda kv: -sum(kv[1][:3]))[:top]:
        t = sum(m[:3])
        print(f"{t:7.1f} {100 * t / grand:5.1f}%  {m[0]:6.1f} {m[1]:6.1f} {m[2]:6.1f} {m[3]:4d}  {mod}")
    print(f"\nfixtures by setup CPU (top {top}): total count")
    for k, v in sorted(fixtures.items(), key=lambda kv: -kv[1])[:top]:
        print(f"{v:7.1f} {counts[k]:4d}  {k}")
    print(f"\ntests (top {top}): setup call teardown")
    for nodeid, e in sorted(tests.items(), key=lambda kv: -sum(kv[1].values()))[:top]:
        print(f"{sum(e.values()):6.1f}  {e['setup']:5.1f} {e['call']:5.1f} {e['teardown']:5.1f}  {nodeid}")




def simulate(directory: str, order: list[str] | None = None, workers: int = 2,
             collection: float | None = None) -> tuple[float, list[float]]:
    """Project the wall time of ``pytest -n WORKERS --dist loadfile`` on an otherwise idle machine
    with ``WORKERS`` cores from the measured CPU times (a test's wall time taken as its CPU time):
    pytest-xdist's rule (a worker gets the next file of the queue when at most 2 of its tests are
    pending), the files in ``order`` (default: :data:`tests.conftest.LONGEST_FIRST` first, then the
    others in path order), each worker starting after its collection CPU time. Returns the makespan
    and each worker's busy time."""
    recs = [json.loads(p.read_text()) for p in sorted(Path(directory).glob("gw*.json"))] \
        or [json.loads(p.read_text()) for p in Path(directory).glob("main.json")]
    files: dict[str, list[float]] = {}
    for rec in recs:
        for nodeid, e in rec["tests"].items():
            files.setdefault(nodeid.split("::")[0], []).append(sum(e.values()))
    if collection is None:
        collection = max(r.get("collection_cpu", 0.0) for r in recs)
    if order is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.conftest import LONGEST_FIRST
        first = [f"tests/{f}" for f in LONGEST_FIRST if f"tests/{f}" in files]
        order = first + sorted(f for f in files if f not in first)
    queue = [list(files[f]) for f in order if f in files]
    pending: list[list[float]] = [[] for _ in range(workers)]
    clock = [collection] * workers
    busy = [0.0] * workers
    for w in range(workers):  # one file each, then a second if at most 2 tests are pending
        if queue:
            pending[w].extend(queue.pop(0))
    for w in range(workers):
        if queue and len(pending[w]) <= 2:
            pending[w].extend(queue.pop(0))
    while any(pending):
        w = min((i for i in range(workers) if pending[i]), key=lambda i: clock[i])
        d = pending[w].pop(0)
        clock[w] += d
        busy[w] += d
        if queue and len(pending[w]) <= 2:
            pending[w].extend(queue.pop(0))
    return max(clock), busy


def lpt_order(directory: str) -> list[str]:
    """The test files by measured CPU time, longest first (their ``tests/`` paths)."""
    recs = [json.loads(p.read_text()) for p in sorted(Path(directory).glob("*.json"))]
    cost: dict[str, float] = defaultdict(float)
    for rec in recs:
        for nodeid, e in rec["tests"].items():
            cost[nodeid.split("::")[0]] += sum(e.values())
    return sorted(cost, key=lambda f: -cost[f])


if __name__ == "__main__":
    report(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 40)
    span, busy = simulate(sys.argv[1])
    print(f"\nprojected wall, 2 idle cores, --dist loadfile, LONGEST_FIRST: {span:.1f} s "
          f"(workers busy {', '.join(f'{b:.1f}' for b in busy)} s after collection)")
    span, busy = simulate(sys.argv[1], lpt_order(sys.argv[1]))
    print(f"projected wall, all files longest first: {span:.1f} s "
          f"(workers busy {', '.join(f'{b:.1f}' for b in busy)} s)")
